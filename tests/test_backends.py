"""Backends by name: the one list of camera backends, board dialects and emulator firmwares,
and the options a rig file may give each, read off its constructor."""

from __future__ import annotations

from pathlib import Path

import pytest

from stripescan.config import rig_config
from stripescan.config.rig_config import load_rig_config
from stripescan.drivers.backends import Backends
from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS
from stripescan.drivers.boards.laser_board import LaserBoard
from stripescan.drivers.cameras.camera import Camera
from stripescan.drivers.cameras.camera_backends import CAMERA_BACKENDS
from stripescan.drivers.emulator import board_emulator
from stripescan.drivers.emulator.board_emulator import FIRMWARES, BoardEmulator
from stripescan.utils.validation import FieldError
from tests.conftest import ROOT
from tests.helpers.yaml_edits import playback_rig_file

RIGS = ROOT / "fixtures" / "rigs"


def test_camera_options_are_the_constructors_keyword_arguments():
    options = CAMERA_BACKENDS.options("v4l2")
    assert list(options) == [
        "device",
        "open_attempts",
        "read_timeout_s",
        "stale_frames",
        "buffer_size",
        "reopen_delay_s",
        "gain",
        "auto_gain",
        "frame_rate",
    ]  # capture_factory and control_ioctl, callables, are for code, not files
    assert options["device"].required and options["device"].kinds == {str, Path, int}
    assert options["auto_gain"].kinds == {bool, type(None)} and options["gain"].default is None
    assert not options["read_timeout_s"].required and options["read_timeout_s"].kinds == {float}
    playback = CAMERA_BACKENDS.options("playback")
    assert list(playback) == ["session", "source_camera", "start_frame"]
    assert playback["source_camera"].kinds == {str, type(None)}


def test_board_options_leave_out_what_the_rig_file_gives_elsewhere():
    for dialect in BOARD_DIALECTS:
        options = BOARD_DIALECTS.options(dialect)
        assert list(options) == [
            "baudrate",
            "timeout_s",
            "retries",
            "watchdog_ms",
            "max_on_ms",
            "heartbeat_s",
        ]
        assert options["heartbeat_s"].kinds == {float, type(None)}


def test_every_dialect_has_a_board_and_an_emulated_firmware():
    assert list(BOARD_DIALECTS) == list(FIRMWARES) == ["stripescan", "horus"]
    for dialect in BOARD_DIALECTS:
        assert issubclass(BOARD_DIALECTS.load(dialect), LaserBoard)


def test_a_class_of_the_wrong_kind_is_refused():
    wrong = Backends("camera backend", Camera, {"board": BOARD_DIALECTS["horus"]})
    with pytest.raises(TypeError, match="not a"):
        wrong.load("board")


def test_a_rig_file_may_set_any_option_of_the_constructor(tmp_path):
    def edit(data):
        data["board"]["heartbeat_s"] = 0.05
        data["cameras"][1].update(source_camera="cam0", start_frame=2)

    config = load_rig_config(playback_rig_file(tmp_path, edit))
    assert config.board.options["heartbeat_s"] == 0.05
    assert config.cameras[1].options["source_camera"] == "cam0"
    camera = config.cameras[1].camera()
    camera.open()
    recorded = [frame for frame in camera.session.frames if frame.camera == "cam0"]
    assert camera.next_record == recorded[2]


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [
        (lambda d: d["board"].update(heartbeat_s="often"), "board.heartbeat_s", "a number"),
        (lambda d: d["board"].update(port=7), "board.port", "a non-empty string"),
        (lambda d: d["cameras"][0].update(start_frame=1.5), "cameras[0].start_frame", "integer"),
        (lambda d: d["board"].update(lasers=[0]), "board.lasers", "a key of a stripescan board"),
    ],
)
def test_an_option_of_the_wrong_kind_names_its_field(tmp_path, edit, field, words):
    with pytest.raises(FieldError) as caught:
        load_rig_config(playback_rig_file(tmp_path, edit))
    assert caught.value.field == field and words in str(caught.value)


def test_a_new_dialect_is_one_module_and_one_line(tmp_path, monkeypatch):
    toy = "tests.helpers.toy_dialect"
    boards = Backends(
        "board dialect",
        LaserBoard,
        {**BOARD_DIALECTS, "toy": f"{toy}:ToyBoard"},
        given=BOARD_DIALECTS.given,
    )
    firmwares = Backends(
        "board firmware", FIRMWARES.base, {**FIRMWARES, "toy": f"{toy}:ToyFirmware"}
    )
    monkeypatch.setattr(rig_config, "BOARD_DIALECTS", boards)
    monkeypatch.setattr(board_emulator, "FIRMWARES", firmwares)

    def edit(data):
        data["board"] = {"dialect": "toy", "greeting": "HI", "timeout_s": 0.2}

    config = load_rig_config(playback_rig_file(tmp_path, edit))
    assert config.board.options == {"greeting": "HI", "timeout_s": 0.2}
    with BoardEmulator(dialect="toy") as emulator:
        with config.board.board(emulator.device, config.lasers) as board:
            assert board.firmware == "HI"
            board.set_laser(2)
            assert emulator.mask == 0b100
        assert emulator.mask == 0
