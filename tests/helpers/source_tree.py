"""The source tree as it is installed: each repository folder's package and every module's
dotted name."""

from __future__ import annotations

from pathlib import Path

from tests.conftest import ROOT

# Repository folder -> the package it is installed as.
FOLDERS = {
    "stripescan": "stripescan",
    "drivers": "stripescan.drivers",
    "calibration": "stripescan.calibration",
    "triangulation": "stripescan.triangulation",
    "modeling": "stripescan.modeling",
}
BARE_NAMES = ("drivers", "calibration", "triangulation", "modeling", "tests", "benchmarks")


def source_modules() -> dict[str, Path]:
    """Every module of the source tree by its installed dotted name -> its file."""
    modules = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join((package, *parts))] = path
    return modules
