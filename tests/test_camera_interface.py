"""The camera interface: backends by name, imported lazily; the context manager; read()."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from stripescan.drivers.cameras.camera import (
    Camera,
    CameraConfigError,
    CameraDisconnected,
    CameraError,
    CameraSettings,
    Frame,
    PlaybackExhausted,
    PlaybackMismatch,
)
from stripescan.drivers.cameras.camera_backends import CAMERA_BACKENDS
from tests.conftest import ROOT, SESSIONS


class Recorder(Camera):
    """A camera that only records which methods were called, in order."""

    def __init__(self, camera_id: str) -> None:
        super().__init__(camera_id)
        self.calls: list[str] = []

    def open(self) -> None:
        self.calls.append("open")

    def close(self) -> None:
        self.calls.append("close")

    def configure(self, *, width, height, pixel_format, exposure_us) -> CameraSettings:
        return CameraSettings(width, height, pixel_format, exposure_us)

    def lighting_changed(self, laser: int, t_ns: int) -> None:
        self.calls.append("lighting_changed")

    def grab(self) -> None:
        self.calls.append("grab")

    def retrieve(self) -> Frame:
        self.calls.append("retrieve")
        return Frame(np.zeros((2, 3), np.uint8), self.id, 0, 0, 1.0)


def test_backends_are_found_by_name():
    from stripescan.drivers.cameras.playback_camera import PlaybackCamera
    from stripescan.drivers.cameras.v4l2_camera import V4L2Camera
    from stripescan.simulator.simulated_camera import SimulatedCamera

    assert CAMERA_BACKENDS.load("v4l2") is V4L2Camera
    assert CAMERA_BACKENDS.load("playback") is PlaybackCamera
    assert CAMERA_BACKENDS.load("simulated") is SimulatedCamera
    assert set(CAMERA_BACKENDS) == {"v4l2", "playback", "simulated"}


def test_an_unknown_backend_lists_the_choices():
    with pytest.raises(
        ValueError, match="unknown camera backend 'usb'; choose one of: playback, v4l2"
    ):
        CAMERA_BACKENDS.load("usb")


def test_backends_are_imported_only_when_asked_for():
    code = (
        "import sys\n"
        "from stripescan.drivers.cameras.camera_backends import CAMERA_BACKENDS\n"
        "cameras = 'stripescan.drivers.cameras.'\n"
        "loaded = [m for m in ('cv2', cameras + 'v4l2_camera', cameras + 'playback_camera')"
        " if m in sys.modules]\n"
        "assert not loaded, loaded\n"
        "CAMERA_BACKENDS.load('playback')\n"
        "assert 'stripescan.drivers.cameras.playback_camera' in sys.modules\n"
        "assert 'stripescan.drivers.cameras.v4l2_camera' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


def test_make_camera_constructs_without_opening():
    camera = CAMERA_BACKENDS.make("playback", "cam0", session=SESSIONS / "fig10", start_frame=3)
    assert camera.id == "cam0"
    with pytest.raises(CameraError, match="not open"):
        _ = camera.remaining
    opened = []
    CAMERA_BACKENDS.make(
        "v4l2", "cam1", device=0, capture_factory=lambda *args: opened.append(args)
    )
    assert opened == []


def test_options_a_backend_does_not_take_are_refused():
    with pytest.raises(TypeError):
        CAMERA_BACKENDS.make("playback", "cam0", device="/dev/video0")


def test_the_context_manager_opens_and_closes_even_on_error():
    camera = Recorder("cam0")
    with pytest.raises(KeyError), camera as entered:
        assert entered is camera
        raise KeyError("inside")
    assert camera.calls == ["open", "close"]


def test_read_is_grab_then_retrieve():
    camera = Recorder("cam0")
    frame = camera.read()
    assert camera.calls == ["grab", "retrieve"]
    assert frame.camera == "cam0"


def test_the_interface_cannot_be_instantiated_and_ids_are_checked():
    with pytest.raises(TypeError):
        Camera("cam0")
    with pytest.raises(ValueError, match="non-empty string"):
        Recorder("")


def test_frames_and_settings_are_frozen():
    frame = Frame(np.zeros((1, 1), np.uint8), "cam0", 0, 0, 1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        frame.seq = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        CameraSettings(1, 1, "GREY", 1.0).width = 2


def test_every_camera_error_is_a_camera_error():
    for error in (CameraDisconnected, CameraConfigError, PlaybackMismatch, PlaybackExhausted):
        assert issubclass(error, CameraError)
    assert issubclass(CameraError, RuntimeError)
