"""The playback camera on the bundled Fig. 10 session: order, times, exact images, laser checks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stripescan.drivers.cameras.camera import (
    CameraConfigError,
    CameraError,
    CameraSettings,
    PlaybackExhausted,
    PlaybackMismatch,
)
from stripescan.drivers.cameras.playback_camera import PlaybackCamera
from stripescan.drivers.session.session_reader import SessionReader
from stripescan.drivers.session.session_writer import _PNG_PARAMS
from tests.conftest import SESSIONS

FIG10 = SESSIONS / "fig10"
RECORDED = {"width": 640, "height": 480, "pixel_format": "GREY", "exposure_us": 4000.0}


@pytest.fixture(scope="module")
def records():
    reader = SessionReader(FIG10)
    return {cam: [f for f in reader.frames if f.camera == cam] for cam in ("cam0", "cam1")}


def play(camera: PlaybackCamera):
    """Read every remaining frame, telling the camera the laser each one was recorded with."""
    while camera.remaining:
        camera.lighting_changed(camera.next_record.laser, 0)
        yield camera.read()


def test_the_fixture_is_what_these_tests_assume(records):
    assert [len(records["cam0"]), len(records["cam1"])] == [92, 92]
    assert [f.laser for f in records["cam0"][:4]] == [-1, 0, 1, 2]


@pytest.mark.parametrize("camera_id", ["cam0", "cam1"])
def test_frames_are_served_in_recorded_order_with_recorded_times_and_images(records, camera_id):
    with PlaybackCamera(camera_id, FIG10) as camera:
        frames = list(play(camera))
    expected = records[camera_id]
    assert [f.t_ns for f in frames] == [r.t_ns for r in expected]
    assert [f.seq for f in frames] == list(range(92))
    assert {f.camera for f in frames} == {camera_id}
    assert [f.exposure_us for f in frames] == [r.exposure_us for r in expected]
    for frame, record in zip(frames, expected, strict=True):
        stored = cv2.imread(str(FIG10 / record.file), cv2.IMREAD_UNCHANGED)
        assert frame.image.dtype == np.uint8
        np.testing.assert_array_equal(frame.image, stored)


def test_images_re_encode_to_the_stored_png_bytes(records):
    with PlaybackCamera("cam0", FIG10) as camera:
        frames = [next(play(camera)) for _ in range(4)]  # one sweep: ambient and lasers 0, 1, 2
    for frame, record in zip(frames, records["cam0"], strict=False):
        ok, encoded = cv2.imencode(".png", frame.image, _PNG_PARAMS)
        assert ok
        assert encoded.tobytes() == (FIG10 / record.file).read_bytes()


def test_a_frame_recorded_under_another_laser_is_refused_and_not_consumed(records):
    first = records["cam0"][0]
    with PlaybackCamera("cam0", FIG10) as camera:
        camera.lighting_changed(0, 0)  # the rig thinks laser 0 is on; the record is ambient
        with pytest.raises(PlaybackMismatch) as refused:
            camera.grab()
        message = str(refused.value)
        assert str(FIG10) in message
        assert first.file in message
        assert "recorded with laser -1" in message
        assert "the rig's laser is 0" in message
        assert camera.remaining == 92
        with pytest.raises(CameraError, match="without a successful grab"):
            camera.retrieve()
        camera.lighting_changed(-1, 0)
        frame = camera.read()
    assert (frame.seq, frame.t_ns) == (0, first.t_ns)


def test_grabbing_before_the_rig_reports_a_laser_is_refused():
    with PlaybackCamera("cam0", FIG10) as camera:
        with pytest.raises(PlaybackMismatch, match="the rig's laser is none reported yet"):
            camera.grab()


def test_start_frame_skips_this_cameras_recorded_frames(records):
    with PlaybackCamera("cam1", FIG10, start_frame=5) as camera:
        assert camera.remaining == 87
        frames = list(play(camera))
    assert [f.t_ns for f in frames] == [r.t_ns for r in records["cam1"][5:]]
    assert frames[0].seq == 5


def test_past_the_end_is_exhausted(records):
    with PlaybackCamera("cam0", FIG10, start_frame=91) as camera:
        camera.lighting_changed(records["cam0"][91].laser, 0)
        assert camera.read().t_ns == records["cam0"][91].t_ns
        assert camera.remaining == 0
        with pytest.raises(PlaybackExhausted, match="no more recorded frames for camera 'cam0'"):
            camera.grab()
    with PlaybackCamera("cam0", FIG10, start_frame=92) as camera, pytest.raises(PlaybackExhausted):
        camera.grab()


def test_a_start_frame_past_the_recording_is_refused_at_open():
    with pytest.raises(CameraError, match="start_frame 93 is past the 92 recorded frames"):
        PlaybackCamera("cam0", FIG10, start_frame=93).open()


def test_a_camera_can_serve_another_recorded_camera(records):
    with PlaybackCamera("left", FIG10, source_camera="cam1") as camera:
        frame = next(play(camera))
    assert frame.camera == "left"
    assert frame.t_ns == records["cam1"][0].t_ns


def test_an_unrecorded_camera_is_refused_naming_the_recorded_ones():
    with pytest.raises(CameraError, match="no camera 'cam2' recorded .*cam0, cam1"):
        PlaybackCamera("cam2", FIG10).open()


def test_configure_accepts_exactly_the_recorded_settings():
    with PlaybackCamera("cam0", FIG10) as camera:
        assert camera.configure(**RECORDED) == CameraSettings(640, 480, "GREY", 4000.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [("width", 320), ("height", 240), ("pixel_format", "YUYV"), ("exposure_us", 4100.0)],
)
def test_configure_refuses_anything_else(field, value):
    with PlaybackCamera("cam0", FIG10) as camera:
        with pytest.raises(CameraConfigError, match=rf"{field}: asked for {value!r}, but it was"):
            camera.configure(**{**RECORDED, field: value})


def test_close_is_idempotent_and_a_closed_camera_is_refused():
    camera = PlaybackCamera("cam0", FIG10)
    camera.close()
    with pytest.raises(CameraError, match="not open"):
        camera.grab()
    with camera:
        assert isinstance(camera.session, SessionReader)
    camera.close()
    with pytest.raises(CameraError, match="not open"):
        _ = camera.remaining
