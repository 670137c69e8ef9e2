"""The V4L2 camera's control logic against a scripted stand-in for cv2.VideoCapture, plus a few
tests on a real camera (``--hardware``; the device is $STRIPESCAN_TEST_CAMERA, default
/dev/video0)."""

from __future__ import annotations

import math
import os
import time

import cv2
import numpy as np
import pytest

from stripescan.drivers.cameras.camera import (
    CameraConfigError,
    CameraDisconnected,
    CameraError,
    CameraSettings,
)
from stripescan.drivers.cameras.v4l2_camera import (
    SELECT_TIMEOUT_ENV,
    V4L2Camera,
    fourcc_code,
    fourcc_text,
    image_from_raw,
)
from tests.test_v4l2_ioctl import AUTOGAIN, FakeKernel

PERIOD_NS = 33_333_000  # 30 fps, a whole number of µs as V4L2 timestamps are
EXPOSURE_US = 10_000.0


def luma(index: int, width: int, height: int) -> np.ndarray:
    """The luma image of the stand-in's frame ``index``: distinct per frame."""
    rows, cols = np.mgrid[0:height, 0:width]
    return ((cols + 3 * rows + 7 * index) % 256).astype(np.uint8)


def colour(y: np.ndarray) -> np.ndarray:
    """The stand-in's colour frame (B, G, R) of luma image ``y``: distinct per channel."""
    return np.dstack([y, 255 - y, y // 2])


class FakeDevice:
    """One physical camera behind the stand-in captures; it outlives each capture (reopens).

    Frames are made on demand, frame k stamped ``t0_ns + k * PERIOD_NS`` (CLOCK_MONOTONIC, a
    minute in the past, unless given). ``fail_grabs`` makes that many grabs fail;
    ``unplugged`` fails opens and grabs.
    """

    def __init__(
        self,
        *,
        formats: tuple[str, ...] = ("YUYV", "GREY", "BGR3", "MJPG"),
        sizes: tuple[tuple[int, int], ...] = ((640, 480), (320, 240)),
        exposure_steps: tuple[int, int] = (1, 5000),
        min_buffers: int = 1,
        honours_manual_exposure: bool = True,
        line_padding: int = 0,
        t0_ns: int | None = None,
        frame_rates: tuple[float, ...] = (30.0, 15.0),
    ) -> None:
        self.formats = formats
        self.frame_rates = frame_rates
        self.sizes = sizes
        self.exposure_steps = exposure_steps
        self.min_buffers = min_buffers
        self.honours_manual_exposure = honours_manual_exposure
        self.line_padding = line_padding
        if t0_ns is None:
            t0_ns = time.monotonic_ns() - 60_000_000_000
        self.t0_ns = t0_ns // 1000 * 1000  # V4L2 stamps whole µs (a struct timeval)
        self.next_frame = 0
        self.fail_grabs = 0
        self.unplugged = False
        self.captures: list[FakeCapture] = []

    def __call__(self, device: object, api: int) -> FakeCapture:
        capture = FakeCapture(self, device, api)
        self.captures.append(capture)
        return capture

    def timestamp_ns(self, index: int) -> int:
        return self.t0_ns + index * PERIOD_NS


class FakeCapture:
    """cv2.VideoCapture with OpenCV's V4L2 backend, as far as the camera uses it."""

    def __init__(self, device: FakeDevice, path: object, api: int) -> None:
        self.device, self.path, self.api = device, path, api
        self.opened = not device.unplugged
        self.sets: list[tuple[int, float]] = []
        self.palette = device.formats[0]
        self.width, self.height = device.sizes[0]
        self.width_set = self.height_set = 0
        self.buffers = 4
        self.convert_rgb = True
        self.mode = 0
        self.auto_exposure = 3  # aperture priority, as UVC cameras start
        self.exposure = 156
        self.gain, self.fps = 32, 30.0
        self.first_capture = True
        self.frame: int | None = None
        self.t_ms = 0.0
        self.rng = np.random.default_rng(0)

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return self.opened

    def release(self) -> None:
        self.opened = False

    def set(self, prop: int, value: float) -> bool:
        self.sets.append((prop, value))
        value = round(value)
        if not self.opened:
            return False
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            self.width_set = value
            return True
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            self.height_set = value
            if self.width_set:
                # S_FMT: the driver picks its nearest size.
                asked = (self.width_set, self.height_set)
                self.width, self.height = min(
                    self.device.sizes, key=lambda s: abs(s[0] - asked[0]) + abs(s[1] - asked[1])
                )
                self.width_set = self.height_set = 0
                self.first_capture = True
            return True
        if prop == cv2.CAP_PROP_FOURCC:
            text = fourcc_text(value)
            if text not in self.device.formats:
                return False
            self.palette, self.first_capture = text, True
            return True
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            if not 1 <= value <= 10:
                return False
            self.buffers, self.first_capture = max(value, self.device.min_buffers), True
            return True
        if prop == cv2.CAP_PROP_CONVERT_RGB:
            self.convert_rgb = bool(value)
            return True
        if prop == cv2.CAP_PROP_MODE:
            self.mode = value
            return True
        if prop == cv2.CAP_PROP_AUTO_EXPOSURE:
            if self.device.honours_manual_exposure:
                self.auto_exposure = value
            return True
        if prop == cv2.CAP_PROP_EXPOSURE:
            if self.auto_exposure != 1:
                return False  # UVC refuses an absolute exposure while auto exposure is on
            low, high = self.device.exposure_steps
            self.exposure = min(max(value, low), high)
            return True
        if prop == cv2.CAP_PROP_GAIN:
            self.gain = value
            return True
        if prop == cv2.CAP_PROP_FPS:
            # S_PARM: the driver takes its nearest frame interval.
            self.fps = min(self.device.frame_rates, key=lambda rate: abs(rate - value))
            return True
        return False

    def get(self, prop: int) -> float:
        values = {
            cv2.CAP_PROP_FRAME_WIDTH: self.width,
            cv2.CAP_PROP_FRAME_HEIGHT: self.height,
            cv2.CAP_PROP_FOURCC: fourcc_code(self.palette),
            cv2.CAP_PROP_BUFFERSIZE: self.buffers,
            cv2.CAP_PROP_CONVERT_RGB: int(self.convert_rgb),
            cv2.CAP_PROP_MODE: self.mode,
            cv2.CAP_PROP_AUTO_EXPOSURE: self.auto_exposure,
            cv2.CAP_PROP_EXPOSURE: self.exposure,
            cv2.CAP_PROP_GAIN: self.gain,
            cv2.CAP_PROP_FPS: self.fps,
            cv2.CAP_PROP_POS_MSEC: 0.0 if self.first_capture else self.t_ms,
        }
        return float(values.get(prop, -1.0))

    def grab(self) -> bool:
        device = self.device
        if not self.opened or device.unplugged:
            return False
        if device.fail_grabs:
            device.fail_grabs -= 1
            return False
        if self.first_capture:
            device.next_frame += 1  # OpenCV drops the first frame after STREAMON
            self.first_capture = False
        self.frame = device.next_frame
        device.next_frame += 1
        seconds, ns = divmod(device.timestamp_ns(self.frame), 1_000_000_000)
        self.t_ms = 1000 * seconds + (ns // 1000) / 1000  # cap_v4l.cpp: from a timeval
        return True

    def retrieve(self) -> tuple[bool, np.ndarray | None]:
        if self.frame is None:
            return False, None
        y = luma(self.frame, self.width, self.height)
        if self.convert_rgb:
            return True, cv2.cvtColor(y, cv2.COLOR_GRAY2BGR)
        if self.palette == "GREY":
            lines = y
        elif self.palette == "BGR3":
            lines = colour(y).reshape(self.height, 3 * self.width)
        else:
            lines = np.empty((self.height, 2 * self.width), np.uint8)
            lines[:, 0::2] = y
            lines[:, 1::2] = self.rng.integers(0, 256, (self.height, self.width), np.uint8)
        pad = np.full((self.height, self.device.line_padding), 0xAA, np.uint8)
        return True, np.hstack([lines, pad]).reshape(1, -1)


def camera_on(device: FakeDevice, path: object = 0, **options) -> V4L2Camera:
    options.setdefault("reopen_delay_s", 0.0)
    return V4L2Camera("cam0", path, capture_factory=device, **options)


def configured(device: FakeDevice, pixel_format: str = "GREY", **options) -> V4L2Camera:
    camera = camera_on(device, **options)
    camera.open()
    camera.configure(width=640, height=480, pixel_format=pixel_format, exposure_us=EXPOSURE_US)
    return camera


@pytest.fixture(autouse=True)
def _select_timeout_env():
    """Each test starts without the variable the camera sets, and the process gets it back."""
    saved = os.environ.pop(SELECT_TIMEOUT_ENV, None)
    yield
    os.environ.pop(SELECT_TIMEOUT_ENV, None)
    if saved is not None:
        os.environ[SELECT_TIMEOUT_ENV] = saved


# --- opening ---------------------------------------------------------------------------------


def test_a_stable_name_is_passed_to_opencv_as_given(tmp_path):
    node = tmp_path / "video7"
    node.touch()
    link = tmp_path / "usb-Cam_123-video-index0"
    link.symlink_to(node)
    device = FakeDevice()
    with camera_on(device, str(link)) as camera:
        assert device.captures[0].path == str(link)
        assert device.captures[0].api == cv2.CAP_V4L2
        assert camera.name == f"{link} (-> {node})"


def test_an_index_is_passed_as_an_int():
    device = FakeDevice()
    with camera_on(device, 3) as camera:
        assert device.captures[0].path == 3
        assert camera.name == "/dev/video3"


def test_a_missing_node_is_refused_with_its_name(tmp_path):
    device = FakeDevice()
    device.unplugged = True
    path = tmp_path / "by-id" / "usb-Cam-video-index0"
    camera = camera_on(device, str(path))
    with pytest.raises(CameraError, match=rf"{path}: cannot open: no such device node"):
        camera.open()
    assert not device.captures[0].opened


def test_an_unreadable_node_names_the_permission(tmp_path, monkeypatch):
    node = tmp_path / "video0"
    node.touch()
    device = FakeDevice()
    device.unplugged = True
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(CameraError, match="permission denied .*'video' group"):
        camera_on(device, str(node)).open()


@pytest.mark.parametrize(("seconds", "expected"), [(2.0, "2"), (0.2, "1"), (2.5, "3")])
def test_the_read_timeout_goes_to_opencv_in_whole_seconds_before_opening(seconds, expected):
    seen = []

    def factory(path, api):
        seen.append(os.environ.get(SELECT_TIMEOUT_ENV))
        return FakeDevice()(path, api)

    V4L2Camera("cam0", 0, read_timeout_s=seconds, capture_factory=factory).open()
    assert seen == [expected]


def test_a_second_different_read_timeout_warns_that_opencv_may_keep_the_first(monkeypatch):
    monkeypatch.setenv(SELECT_TIMEOUT_ENV, "5")
    with pytest.warns(RuntimeWarning, match="once per process"):
        camera_on(FakeDevice(), read_timeout_s=2.0).open()


def test_bad_options_are_refused_at_construction():
    for options in ({"buffer_size": 0}, {"buffer_size": 11}, {"read_timeout_s": 0.0}):
        with pytest.raises(ValueError):
            camera_on(FakeDevice(), **options)
    with pytest.raises(ValueError):
        V4L2Camera("cam0", -1)


def test_close_is_idempotent_and_releases():
    device = FakeDevice()
    camera = camera_on(device)
    camera.close()  # never opened
    with camera:
        assert device.captures[0].opened
    assert not device.captures[0].opened
    camera.close()
    with pytest.raises(CameraError, match="not open"):
        camera.grab()


# --- configuring -----------------------------------------------------------------------------


def test_configure_asks_for_raw_lossless_manual_capture_and_reads_it_back():
    device = FakeDevice()
    camera = configured(device, buffer_size=2)
    assert camera.settings == CameraSettings(640, 480, "GREY", EXPOSURE_US)
    props = [prop for prop, _ in device.captures[0].sets]
    asked = dict(device.captures[0].sets)
    assert fourcc_text(asked[cv2.CAP_PROP_FOURCC]) == "GREY"
    assert asked[cv2.CAP_PROP_CONVERT_RGB] == 0
    assert asked[cv2.CAP_PROP_MODE] == 0
    assert asked[cv2.CAP_PROP_AUTO_EXPOSURE] == 1
    assert asked[cv2.CAP_PROP_EXPOSURE] == 100  # 10 000 µs in 100 µs units
    assert asked[cv2.CAP_PROP_BUFFERSIZE] == 2
    # Manual exposure before the exposure value; the format before the size.
    assert props.index(cv2.CAP_PROP_AUTO_EXPOSURE) < props.index(cv2.CAP_PROP_EXPOSURE)
    assert props.index(cv2.CAP_PROP_FOURCC) < props.index(cv2.CAP_PROP_FRAME_HEIGHT)


def test_gain_auto_gain_and_frame_rate_are_set_and_read_back():
    kernel = FakeKernel()
    opened = []

    def control_ioctl(path: str):
        opened.append(path)
        return kernel, lambda: None

    device = FakeDevice()
    configured(device, gain=40, auto_gain=False, frame_rate=15.0, control_ioctl=control_ioctl)
    capture = device.captures[0]
    assert (capture.gain, capture.fps) == (40, 15.0)
    assert kernel.values[AUTOGAIN] == 0 and opened == ["/dev/video0"]
    # Auto gain off before the gain: a driver refuses a manual gain while auto gain is on.
    assert [prop for prop, _ in capture.sets].count(cv2.CAP_PROP_GAIN) == 1


def test_a_frame_rate_or_auto_gain_the_camera_cannot_give_is_refused_by_name():
    with pytest.raises(CameraConfigError, match=r"CAP_PROP_FPS: asked for 60, reads back 30"):
        configured(FakeDevice(), frame_rate=60.0)
    no_autogain = FakeKernel()
    del no_autogain.values[AUTOGAIN]
    with pytest.raises(CameraConfigError, match=r"auto_gain: asked for False, the camera has no"):
        configured(
            FakeDevice(), auto_gain=False, control_ioctl=lambda path: (no_autogain, lambda: None)
        )
    with pytest.raises(ValueError, match="frame_rate must be > 0"):
        V4L2Camera("cam0", 0, frame_rate=0.0)


def test_exposure_is_rounded_to_the_100_us_step_and_reported_as_read_back():
    camera = camera_on(FakeDevice())
    camera.open()
    settings = camera.configure(width=640, height=480, pixel_format="GREY", exposure_us=4049.0)
    assert settings.exposure_us == 4000.0


def test_mjpg_is_refused_before_anything_is_asked_of_the_device():
    device = FakeDevice()
    camera = camera_on(device)
    camera.open()
    with pytest.raises(CameraConfigError, match="'MJPG' refused: its lossy"):
        camera.configure(width=640, height=480, pixel_format="MJPG", exposure_us=EXPOSURE_US)
    assert device.captures[0].sets == []


@pytest.mark.parametrize(
    ("device", "request_", "message"),
    [
        (
            FakeDevice(formats=("YUYV", "MJPG")),
            {"pixel_format": "GREY"},
            r"/dev/video0: CAP_PROP_FOURCC: asked for 'GREY', refused \(set\(\) returned False\) "
            r"and reads back 'YUYV'",
        ),
        (
            FakeDevice(),
            {"width": 800, "height": 600},
            "/dev/video0: CAP_PROP_FRAME_WIDTH: asked for 800, reads back 640",
        ),
        (
            FakeDevice(),
            {"exposure_us": 600_000.0},
            r"CAP_PROP_EXPOSURE: asked for 6000 \(x 100 µs\), reads back 5000 \(x 100 µs\)",
        ),
        (
            FakeDevice(min_buffers=3),
            {},
            "CAP_PROP_BUFFERSIZE: asked for 1, reads back 3",
        ),
        (
            FakeDevice(honours_manual_exposure=False),
            {},
            "CAP_PROP_EXPOSURE: asked for 100 .*refused",
        ),
    ],
)
def test_a_setting_refused_or_read_back_different_is_named(device, request_, message):
    camera = camera_on(device)
    camera.open()
    asked = {"width": 640, "height": 480, "pixel_format": "GREY", "exposure_us": EXPOSURE_US}
    with pytest.raises(CameraConfigError, match=message):
        camera.configure(**{**asked, **request_})


def test_grab_before_configure_is_refused():
    camera = camera_on(FakeDevice())
    camera.open()
    with pytest.raises(CameraError, match="configure"):
        camera.grab()


# --- decoding ----------------------------------------------------------------------------------


@pytest.mark.parametrize("pixel_format", ["GREY", "YUYV"])
@pytest.mark.parametrize("padding", [0, 64])
def test_the_image_is_exactly_the_luma_plane(pixel_format, padding):
    device = FakeDevice(line_padding=padding)
    camera = configured(device, pixel_format)
    frame = camera.read()
    assert frame.image.dtype == np.uint8
    assert frame.image.shape == (480, 640)
    np.testing.assert_array_equal(frame.image, luma(device.captures[0].frame, 640, 480))


@pytest.mark.parametrize("padding", [0, 64])
def test_a_bgr3_image_is_the_three_channels(padding):
    device = FakeDevice(line_padding=padding)
    frame = configured(device, "BGR3").read()
    assert frame.image.dtype == np.uint8 and frame.image.shape == (480, 640, 3)
    np.testing.assert_array_equal(frame.image, colour(luma(device.captures[0].frame, 640, 480)))


def test_image_from_raw_refuses_a_short_buffer():
    with pytest.raises(CameraError, match="at least 24 bytes for 4x3, found 23"):
        image_from_raw(np.zeros((1, 23), np.uint8), 4, 3, "YUYV")


def test_retrieve_without_grab_is_refused():
    camera = configured(FakeDevice())
    with pytest.raises(CameraError, match="without a successful grab"):
        camera.retrieve()
    camera.read()
    with pytest.raises(CameraError, match="without a successful grab"):
        camera.retrieve()


# --- timestamps and stale frames -------------------------------------------------------------


def test_frames_carry_the_kernel_timestamp_in_ns_and_count_up():
    device = FakeDevice()
    camera = configured(device)
    frames = [camera.read() for _ in range(5)]
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    first = device.captures[0].frame - 4
    assert [f.t_ns for f in frames] == [device.timestamp_ns(first + i) for i in range(5)]
    assert all(f.camera == "cam0" and f.exposure_us == EXPOSURE_US for f in frames)


def frame_index(device: FakeDevice) -> int:
    return device.captures[-1].frame


def test_after_a_switch_frames_exposed_before_it_are_discarded():
    device = FakeDevice()
    camera = configured(device)
    before = camera.read()
    n = frame_index(device) + 1  # the next frame the camera will produce
    camera.lighting_changed(0, device.timestamp_ns(n) + 5 * PERIOD_NS // 2)
    frame = camera.read()
    # n is discarded as the minimum; n+1 and n+2 began exposing (t - 10 ms) before the switch.
    assert frame_index(device) == n + 3
    assert frame.t_ns == device.timestamp_ns(n + 3)
    assert frame.seq == before.seq + 4
    np.testing.assert_array_equal(frame.image, luma(n + 3, 640, 480))
    # The switch is handled once: the next read takes the next frame.
    assert camera.read().seq == frame.seq + 1


def test_a_frame_stamped_after_the_switch_is_still_stale_when_its_exposure_began_before():
    device = FakeDevice()
    camera = configured(device, stale_frames=0)
    camera.read()
    n = frame_index(device) + 1
    camera.lighting_changed(1, device.timestamp_ns(n) - 5_000_000)
    camera.read()
    assert frame_index(device) == n + 1


@pytest.mark.parametrize("stale_frames", [0, 1, 2])
def test_at_least_stale_frames_are_discarded_even_after_an_old_switch(stale_frames):
    device = FakeDevice()
    camera = configured(device, stale_frames=stale_frames)
    camera.read()
    n = frame_index(device) + 1
    camera.lighting_changed(-1, device.t0_ns - 1)
    camera.read()
    assert frame_index(device) == n + stale_frames


def test_discarding_is_bounded_and_blames_the_clock():
    device = FakeDevice()
    camera = configured(device, stale_frames=1, buffer_size=1)
    camera.read()
    n = frame_index(device) + 1
    camera.lighting_changed(0, device.timestamp_ns(n) + 10**10)
    with pytest.raises(CameraError, match="still stale after discarding 4 frames.*CLOCK_MONOTONIC"):
        camera.grab()
    assert frame_index(device) == n + 4


def test_timestamps_not_on_the_monotonic_clock_are_refused():
    device = FakeDevice(t0_ns=time.time_ns())  # CLOCK_REALTIME
    camera = configured(device)
    with pytest.raises(CameraError, match="ahead of time.monotonic_ns"):
        camera.grab()


# --- reopening -------------------------------------------------------------------------------


def test_a_failed_grab_reopens_and_reapplies_the_settings():
    device = FakeDevice()
    camera = configured(device)
    first = camera.read()
    device.fail_grabs = 2
    frame = camera.read()
    assert len(device.captures) == 3
    assert not device.captures[0].opened and not device.captures[1].opened
    # Every reopen asked for the same settings.
    assert device.captures[2].sets == device.captures[0].sets
    assert frame.seq == first.seq + 1
    np.testing.assert_array_equal(frame.image, luma(frame_index(device), 640, 480))


def test_a_camera_that_stays_away_raises_disconnected_naming_device_and_attempts():
    device = FakeDevice()
    camera = configured(device, open_attempts=3)
    camera.read()
    device.unplugged = True
    with pytest.raises(
        CameraDisconnected,
        match=r"/dev/video0: no frame after 3 reopen attempts \(last failure: .*cannot open",
    ):
        camera.grab()
    assert len(device.captures) == 4
    assert not any(capture.opened for capture in device.captures)


def test_reads_that_keep_failing_raise_disconnected():
    device = FakeDevice()
    camera = configured(device, open_attempts=2)
    device.fail_grabs = 10
    with pytest.raises(CameraDisconnected, match="2 reopen attempts.*grab\\(\\) failed"):
        camera.read()


# --- a real camera -----------------------------------------------------------------------------

REAL_DEVICE = os.environ.get("STRIPESCAN_TEST_CAMERA", "/dev/video0")


@pytest.fixture
def real_camera():
    with V4L2Camera("cam0", REAL_DEVICE) as camera:
        yield camera


@pytest.mark.hardware
def test_real_camera_configures_grey_640x480_and_reads_it_back(real_camera):
    settings = real_camera.configure(
        width=640, height=480, pixel_format="GREY", exposure_us=EXPOSURE_US
    )
    assert (settings.width, settings.height, settings.pixel_format) == (640, 480, "GREY")
    assert math.isclose(settings.exposure_us, EXPOSURE_US, abs_tol=100)


@pytest.mark.hardware
def test_real_camera_gives_ten_frames_with_increasing_monotonic_timestamps(real_camera):
    real_camera.configure(width=640, height=480, pixel_format="GREY", exposure_us=EXPOSURE_US)
    frames = [real_camera.read() for _ in range(10)]
    now = time.monotonic_ns()
    assert all(f.image.shape == (480, 640) and f.image.dtype == np.uint8 for f in frames)
    stamps = [f.t_ns for f in frames]
    assert all(a < b for a, b in zip(stamps, stamps[1:], strict=False))
    assert now - 10 * 10**9 < stamps[-1] <= now
    assert [f.seq for f in frames] == sorted(f.seq for f in frames)


@pytest.mark.hardware
def test_real_camera_discards_frames_exposed_before_a_switch(real_camera):
    settings = real_camera.configure(
        width=640, height=480, pixel_format="GREY", exposure_us=EXPOSURE_US
    )
    previous = real_camera.read()
    switch_ns = time.monotonic_ns()
    real_camera.lighting_changed(-1, switch_ns)
    frame = real_camera.read()
    assert frame.seq >= previous.seq + 2  # at least one frame discarded
    assert frame.t_ns - round(settings.exposure_us * 1000) >= switch_ns


@pytest.mark.hardware
def test_real_camera_lists_its_modes_and_takes_auto_gain_off_and_a_listed_frame_rate():
    from stripescan.drivers.devices import query_modes

    modes = query_modes(REAL_DEVICE)
    names = {control.name.lower() for control in modes.controls}
    sizes = dict(modes.formats)
    (fmt,) = [f for f in sizes if f.fourcc in ("GREY", "YUYV")][:1]
    size = next(s for s in sizes[fmt] if s.rates_fps)
    rate = size.rates_fps[-1]  # the slowest the size offers
    has_autogain = any("gain" in name and "auto" in name for name in names)
    with V4L2Camera(
        "cam0", REAL_DEVICE, frame_rate=rate, auto_gain=False if has_autogain else None
    ) as camera:
        settings = camera.configure(
            width=size.width, height=size.height, pixel_format=fmt.fourcc, exposure_us=EXPOSURE_US
        )
        assert (settings.width, settings.height) == (size.width, size.height)
