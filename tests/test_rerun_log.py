"""The Rerun recording of a replay, read back by Rerun's own tool (``rerun rrd verify`` and
``rerun rrd print``, independent of our logging): every frame, pose, stripe line and sweep is
there, and the voxels and the model."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from stripescan.cli import main
from stripescan.drivers.session import SessionReader
from tests.conftest import SESSIONS

FIXTURE = SESSIONS / "fig10"
_CHUNK = re.compile(r"^Chunk\(\S+\) with (\d+) rows \([^)]*\) - (\S+) - data columns: \[(.*)\]")


def rerun_tool() -> Path:
    """The ``rerun`` command beside this interpreter (rerun-sdk brings it)."""
    tool = Path(sys.executable).with_name("rerun")
    assert tool.is_file(), f"no {tool}: pip install 'stripescan[rerun]'"
    return tool


def rows_by_entity(recording: Path) -> tuple[Counter, dict[str, set[str]]]:
    """What ``rerun rrd print`` says the recording holds: rows and columns per entity."""
    printed = subprocess.run(
        [rerun_tool(), "rrd", "print", str(recording)], capture_output=True, text=True, check=True
    ).stdout
    rows, columns = Counter(), {}
    for line in printed.splitlines():
        match = _CHUNK.match(line)
        if match:
            rows[match[2]] += int(match[1])
            columns.setdefault(match[2], set()).update(match[3].split())
    return rows, columns


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rerun") / "replay"
    status = main(["replay", str(FIXTURE), "--out", str(out), "--nodes", "50", "--quiet",
                   "--rerun"])  # fmt: skip
    assert status == 0
    return out / "replay.rrd"


def test_rerun_reads_the_recording_back(recording):
    verified = subprocess.run([rerun_tool(), "rrd", "verify", str(recording)],
                              capture_output=True, text=True)  # fmt: skip
    assert verified.returncode == 0, verified.stderr


def test_every_frame_pose_and_sweep_is_in_the_recording_with_the_model(recording):
    rows, columns = rows_by_entity(recording)
    session = SessionReader(FIXTURE)
    camera = "/world/flange/sensor/cam0"
    per_camera = sum(frame.camera == "cam0" for frame in session.frames)
    assert rows[f"{camera}/image"] == per_camera
    assert "EncodedImage:blob" in columns[f"{camera}/image"]
    assert "Pinhole:image_from_camera" in columns[camera]
    laser_frames = sum(frame.camera == "cam0" and frame.laser >= 0 for frame in session.frames)
    assert rows[f"{camera}/image/stripes"] == laser_frames  # every laser frame found its line
    assert rows["/world/flange"] == len(session.frames)
    assert rows["/world/points"] == len(session.sweeps())
    assert "Boxes3D:centers" in columns["/world/obstacles"]
    assert "Mesh3D:triangle_indices" in columns["/world/model/50/mesh"]
    assert "LineStrips3D:strips" in columns["/world/model/50/graph"]


def test_rerun_options_are_refused_for_a_batch(tmp_path, capsys):
    status = main(["replay", str(FIXTURE), str(FIXTURE), "--out", str(tmp_path), "--rerun"])
    assert status == 2 and "not a batch" in capsys.readouterr().err
