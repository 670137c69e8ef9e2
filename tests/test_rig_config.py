"""The scanning rig file: the bundled ones load, and every mistake names the file and field."""

from __future__ import annotations

import pytest

from stripescan.config.rig_config import load_rig_config
from stripescan.utils.validation import FieldError
from tests.conftest import ROOT
from tests.helpers.yaml_edits import delete_field, playback_rig_file, set_field

RIGS = ROOT / "fixtures" / "rigs"
STEP = {"position_mm": [0, 0, 900], "rotation_deg": [180, 0, 0]}


def test_bundled_rig_files_load():
    playback = load_rig_config(RIGS / "fig10-playback.yaml")
    assert [c.backend for c in playback.cameras] == ["playback", "playback"]
    assert playback.board.port is None and playback.poses.source == "session"
    live = load_rig_config(RIGS / "fig10-live.yaml")
    assert [c.backend for c in live.cameras] == ["simulated", "simulated"]
    assert live.poses.source == "robot" and live.robot.backend == "tcp"
    assert live.sweeps == len(live.robot.path) == 23
    assert live.robot.robot().stream.address == "127.0.0.1:30010"
    bench = load_rig_config(RIGS / "bench-v4l2.yaml")
    assert bench.cameras[0].options["device"].startswith("/dev/v4l/by-id/")
    assert bench.board.port.startswith("/dev/serial/by-id/")
    assert bench.board.dialect == "horus" and bench.sweeps == 20
    assert bench.settle_s == pytest.approx(0.04)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (set_field("format_version", 2), "field 'format_version': expected 1"),
        (set_field("cameras[0].backend", "gige"), "field 'cameras[0].backend': expected one of"),
        (delete_field("cameras[0].session"), "field 'cameras[0].session': expected a value"),
        (
            set_field("cameras[0].device", "/dev/video0"),
            "field 'cameras[0].device': expected a key",
        ),
        (
            set_field("cameras[1].id", "cam0"),
            "field 'cameras[1].id': expected a camera id used once",
        ),
        (set_field("cameras[0].pixel_format", "MJPG"), "field 'cameras[0].pixel_format'"),
        (set_field("cameras[0].width", -640), "field 'cameras[0].width': expected a positive"),
        (set_field("lasers", [0, 3]), "field 'lasers': expected laser ids calibrated"),
        (set_field("board.dialect", "grbl"), "field 'board.dialect': expected one of"),
        (set_field("board.retries", "three"), "field 'board.retries'"),
        (
            set_field("board.watchdog_ms", 5),
            "field 'board.watchdog_ms': expected an integer in 20..60000 ms, got 5",
        ),
        (set_field("board.retries", -1), "field 'board.retries': expected a non-negative"),
        (
            set_field("board.heartbeat_s", 5.0),
            "field 'board.heartbeat_s': expected a positive number of seconds shorter",
        ),
        (set_field("poses.source", "gps"), "field 'poses.source': expected one of"),
        (set_field("poses.file", "p.csv"), "field 'poses.file': expected a key of a session"),
        (set_field("sweep.count", 0), "field 'sweep.count': expected a whole number"),
        (set_field("sweep.mode", "parallel"), "field 'sweep.mode': expected one of"),
        (
            set_field("poses", {"source": "robot"}),
            "field 'robot': expected a robot, for poses from source robot",
        ),
        (
            set_field("poses", {"source": "stream", "adress": "h:1"}),
            "field 'poses.adress': expected a key of a stream pose source",
        ),
        (
            set_field("poses", {"source": "log", "file": "p.csv", "follow": "yes"}),
            "field 'poses.follow': expected true or false",
        ),
        (set_field("robot", {"address": "h:1"}), "field 'robot.path': expected a list of one"),
        (
            set_field("robot", {"address": "nowhere", "path": [STEP]}),
            "field 'robot.address': expected host:port",
        ),
        (
            set_field("robot", {"address": "h:1", "path": [{"position_mm": [0, 0]}]}),
            "field 'robot.path[0].position_mm'",
        ),
        (
            set_field("robot", {"address": "h:1", "speed": 3, "path": [STEP]}),
            "field 'robot.speed': expected a key of a tcp robot",
        ),
        (
            set_field("robot", {"address": "h:1", "settle_s": -1, "path": [STEP]}),
            "field 'robot.settle_s': expected a time >= 0 (s), got -1",
        ),
        (set_field("sweeps", 3), "field 'sweeps'"),
    ],
)
def test_mistakes_name_the_file_and_field(tmp_path, edit, message):
    path = playback_rig_file(tmp_path, edit)
    with pytest.raises(FieldError) as error:
        load_rig_config(path)
    assert str(error.value).startswith(str(path)), str(error.value)
    assert message in str(error.value)


def test_the_sweep_mode_is_sequential_unless_the_lasers_are_asked_for_together(tmp_path):
    assert not load_rig_config(RIGS / "fig10-playback.yaml").together
    together = load_rig_config(playback_rig_file(tmp_path, set_field("sweep.mode", "together")))
    assert together.together


def test_sessions_store_png_unless_the_rig_file_says_netpbm(tmp_path):
    assert load_rig_config(RIGS / "fig10-playback.yaml").images == "png"
    netpbm = load_rig_config(playback_rig_file(tmp_path, set_field("images", "netpbm")))
    assert netpbm.images == "netpbm"
    expected = r"field 'images': expected one of png, netpbm, got 'jpeg'"
    with pytest.raises(FieldError, match=expected):
        load_rig_config(playback_rig_file(tmp_path, set_field("images", "jpeg")))


def test_cameras_must_be_those_of_the_calibration(tmp_path):
    def rename(data):
        data["cameras"][1]["id"] = "left"

    with pytest.raises(FieldError, match=r"field 'cameras': expected the cameras of"):
        load_rig_config(playback_rig_file(tmp_path, rename))


def test_fixed_pose_is_read_as_position_and_quaternion(tmp_path):
    pose = {"position_mm": [1, 2, 3], "rotation_deg": [180, 0, 0]}
    config = load_rig_config(
        playback_rig_file(tmp_path, set_field("poses", {"source": "fixed", "pose": pose}))
    )
    assert config.poses.pose == pytest.approx((1, 2, 3, 1, 0, 0, 0), abs=1e-12)
    assert config.poses.open().pose_at(123) == config.poses.pose


def test_a_robot_path_sets_the_sweep_count_and_bounds_it(tmp_path):
    def robot(count):
        def edit(data):
            data["robot"] = {"address": "127.0.0.1:30010", "path": [STEP, STEP]}
            data["sweep"]["count"] = count

        return edit

    assert load_rig_config(playback_rig_file(tmp_path, robot(1))).sweeps == 1
    with pytest.raises(FieldError, match=r"'sweep.count': expected at most the robot path's 2"):
        load_rig_config(playback_rig_file(tmp_path, robot(3)))
