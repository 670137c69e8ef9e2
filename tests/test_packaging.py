"""The installed suite: one import name, ``stripescan``, holding every module of the source tree.

The repository keeps the library folders the design names at its top (drivers/, calibration/,
triangulation/, modeling/) beside the application's stripescan/, and pyproject.toml maps them into
the one package. These tests build the real wheel and import every module in a fresh
interpreter, so a folder left out of the package list, or a module that still imports a folder
by its bare name (which works only from a checkout), fails here.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile

from tests.conftest import ROOT
from tests.helpers.source_tree import BARE_NAMES, FOLDERS, source_modules


def test_the_package_list_maps_every_folder_of_the_tree():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages = {name for name, path in source_modules().items() if path.name == "__init__.py"}
    assert set(config["packages"]) == packages
    mapped = {package: folder for folder, package in FOLDERS.items() if package != folder}
    assert config["package-dir"] == mapped


def test_the_wheel_holds_one_top_level_name_and_every_module(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for folder in FOLDERS:
        shutil.copytree(
            ROOT / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__")
        )
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(source)],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("stripescan-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    assert {name for name in top if not name.endswith(".dist-info")} == {"stripescan"}
    installed = {"/".join(module.split(".")) for module in source_modules()}
    files = {name.removesuffix(".py").removesuffix("/__init__") for name in names}
    assert installed <= files, sorted(installed - files)


def test_every_module_imports_by_its_one_name_alone(tmp_path):
    # From a folder outside the checkout, so that no bare folder name can be found by accident.
    # A __main__ module is a script: importing it runs the command.
    names = sorted(name for name in source_modules() if not name.endswith(".__main__"))
    script = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        f"bare = sorted(m for m in sys.modules if m.split('.')[0] in {BARE_NAMES!r})\n"
        "assert not bare, bare\n"
    )
    subprocess.run([sys.executable, "-c", script], cwd=tmp_path, check=True)


def test_no_two_modules_share_a_name():
    # A name says what a module holds; two of one name in the tree would hold two things.
    files = [
        path
        for folder in (*FOLDERS, "tests", "benchmarks")
        for path in (ROOT / folder).rglob("*.py")
        if path.stem not in ("__init__", "__main__")
    ]
    names = [path.stem for path in files]
    shared = sorted({name for name in names if names.count(name) > 1})
    assert not shared, [str(p.relative_to(ROOT)) for p in files if p.stem in shared]
