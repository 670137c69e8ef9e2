"""The Rerun recording of a replay, read back by Rerun's own tool (``rerun rrd verify`` and
``rerun rrd print``, independent of our logging): every frame, pose, stripe line and sweep is
there, and the voxels and the model."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time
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


def test_the_recording_streams_to_a_rerun_server_when_one_is_asked_for(tmp_path):
    """A Rerun server (``rerun --save``: what a viewer receives, saved) gets the replay
    over gRPC, and no file is written into the output folder."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    received = tmp_path / "received.rrd"
    server = subprocess.Popen(
        [rerun_tool(), "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket() as client:
                if client.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        out = tmp_path / "replay"
        status = main(["replay", str(FIXTURE), "--out", str(out), "--nodes", "50", "--quiet",
                       "--rerun-connect", url])  # fmt: skip
        assert status == 0 and not (out / "replay.rrd").exists()
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    rows, _ = rows_by_entity(received)
    assert rows["/world/flange/sensor/cam0/image"] == 92 and rows["/world/model/50/graph"] == 1
