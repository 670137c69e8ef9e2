"""The stripescan command: help on every subcommand, simulate and info, bad input."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from stripescan.cli import build_parser, main
from tests.helpers.simulated import short_scene


def subcommands() -> list[str]:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


def test_every_subcommand_has_help(capsys):
    assert {"simulate", "info"} <= set(subcommands())
    for name in subcommands():
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        assert done.value.code == 0
        assert f"usage: stripescan {name}" in capsys.readouterr().out


@pytest.mark.parametrize("module", ["stripescan", "stripescan.cli"])
def test_the_command_runs_as_a_module(module):
    result = subprocess.run(
        [sys.executable, "-m", module, "--help"], capture_output=True, text=True
    )
    assert result.returncode == 0 and "simulate" in result.stdout
    assert "usage: stripescan" in result.stdout


def test_simulate_then_info(tmp_path, capsys):
    scene = short_scene(tmp_path, sweeps=1)
    assert main(["simulate", str(scene), "--out", str(tmp_path / "s"), "--quiet"]) == 0
    assert "1 sweeps, 8 frames" in capsys.readouterr().out
    assert main(["info", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert "status complete, 8 frames in 1 sweeps" in out and "cam1: 640x480 GREY" in out


def test_simulate_refuses_to_overwrite_a_session(tmp_path, capsys):
    scene = short_scene(tmp_path, sweeps=1)
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "keep.txt").write_text("precious")
    assert main(["simulate", str(scene), "--out", str(tmp_path / "s")]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert (tmp_path / "s" / "keep.txt").read_text() == "precious"


def test_bad_scene_is_a_clear_error(tmp_path, capsys):
    scene = tmp_path / "bad.yaml"
    scene.write_text("format_version: 1\nname: x\nshapes: []\npath: {kind: spiral}\n")
    assert main(["simulate", str(scene), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "path.kind" in err and "spiral" in err
    assert not (tmp_path / "s").exists()


def test_info_on_a_torn_session_exits_1(tmp_path, capsys):
    scene = short_scene(tmp_path, sweeps=1)
    main(["simulate", str(scene), "--out", str(tmp_path / "s"), "--quiet"])
    info = tmp_path / "s" / "session.yaml"
    info.write_text(info.read_text().replace("status: complete", "status: recording"))
    assert main(["info", str(tmp_path / "s")]) == 1
    assert "warning" in capsys.readouterr().out


def _scene_with(folder, edit) -> str:
    """The short scene, edited by ``edit``, as a file in ``folder``."""
    scene = yaml.safe_load(short_scene(folder).read_text())
    edit(scene)
    path = folder / "edited.yaml"
    path.write_text(yaml.safe_dump(scene))
    return str(path)


def _tiny_step(scene: dict) -> None:
    scene["path"]["step_mm"] = 1e-9


def _tiny_voxel(scene: dict) -> None:
    scene["workspace"]["voxel_mm"] = 1e-300


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (lambda t: ["simulate", str(t), "--out", str(t / "s")], "Is a directory"),
        (lambda t: ["simulate", str(short_scene(t)), "--out", str(t / "scene.yaml")],
         "Not a directory"),
        (lambda t: ["emulate-board", "--log", str(t)], "Is a directory"),
        (lambda t: ["simulate", _scene_with(t, _tiny_step), "--out", str(t / "s")],
         "'path.step_mm': expected a step giving at most 100000 sweeps"),
        (lambda t: ["simulate", _scene_with(t, _tiny_voxel), "--out", str(t / "s")],
         "'workspace.voxel_mm': expected at most 100000 voxels"),
    ],
    ids=["scene is a folder", "out is a file", "log is a folder", "tiny raster step",
         "tiny voxel"],
)  # fmt: skip
def test_bad_input_is_an_error_not_a_traceback(tmp_path, capsys, argv, said):
    assert main(argv(tmp_path)) == 2
    assert said in capsys.readouterr().err


@pytest.mark.parametrize("size", ["0", "-10", "nan"])
def test_a_voxel_size_must_be_positive(tmp_path, capsys, size):
    with pytest.raises(SystemExit) as done:
        main(["model", str(tmp_path / "v.ply"), "--voxel-mm", size])
    assert done.value.code == 2
    assert "--voxel-mm: expected a positive voxel size in mm" in capsys.readouterr().err


def test_a_yaml_file_that_is_not_utf8_is_named(tmp_path, capsys):
    scene = tmp_path / "latin1.yaml"
    scene.write_bytes("name: caf\u00e9\n".encode("latin-1"))
    assert main(["simulate", str(scene), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert f"{scene}: expected a UTF-8 text file, got byte 0xe9 at offset 9" in err
