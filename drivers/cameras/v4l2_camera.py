"""A V4L2 camera through OpenCV's V4L2 backend, lossless formats only, decoded by us.

What this relies on in OpenCV's ``modules/videoio/src/cap_v4l.cpp`` (the 4.x/5.x source whose log
strings match the opencv-python-headless 5.1 binary):

- ``VideoCapture(path, CAP_V4L2)`` calls ``::open(path)`` on the path as given, so a stable
  ``/dev/v4l/by-id/…`` symlink works without resolving it; an int ``N`` opens ``/dev/videoN``.
  Opening the stable name again on every reopen follows a camera that re-enumerated under
  another ``/dev/videoN``.
- With ``CAP_PROP_CONVERT_RGB`` false, ``retrieve()`` returns the driver's buffer untouched as a
  1 x N uint8 Mat (N = the buffer's ``bytesused``): GREY is H lines of W bytes, YUYV is H lines
  of Y0 U Y1 V … (2W bytes), BGR3 H lines of B G R … (3W bytes). :func:`image_from_raw` takes
  the luma, or the three channels, from it, so no colour conversion touches the levels. (With
  conversion on, GREY and YUYV go through cvtColor to BGR.)
- ``CAP_PROP_POS_MSEC`` after a grab is the V4L2 buffer timestamp, ``1000 * tv_sec + tv_usec /
  1000`` ms (0 before the first grab); with V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC drivers (uvcvideo
  by default) that is CLOCK_MONOTONIC, the clock of ``time.monotonic_ns()``.
- ``grab()`` requeues the previously dequeued buffer and dequeues the next, so grabbing again
  without ``retrieve()`` discards a frame without decoding it.
- Properties are raw V4L2 control values unless ``OPENCV_VIDEOIO_V4L_RANGE_NORMALIZED`` is set;
  ``CAP_PROP_MODE`` 0 turns normalisation off for this capture. ``CAP_PROP_AUTO_EXPOSURE`` is
  V4L2_CID_EXPOSURE_AUTO (1 = manual), ``CAP_PROP_EXPOSURE`` is V4L2_CID_EXPOSURE_ABSOLUTE in
  100 µs units (rounded to an integer). Changing FOURCC, size or BUFFERSIZE restarts the stream,
  and a size change may make the driver fall back to another pixel format, so every setting is
  read back after all of them are applied.
- The wait for a frame is a ``select()`` whose timeout, in whole seconds (default 10), comes
  from the environment variable ``OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT``, read into a
  function-local static the first time any V4L2 capture in the process waits. OpenCV has no
  per-capture read timeout for V4L2 (``CAP_PROP_READ_TIMEOUT_MSEC`` is not supported), hence
  the environment variable, set before opening.
"""

from __future__ import annotations

import errno
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from stripescan.drivers.cameras.camera import (
    Camera,
    CameraConfigError,
    CameraDisconnected,
    CameraError,
    CameraSettings,
    Frame,
    realtime_of,
)
from stripescan.drivers.cameras.v4l2_ioctl import (
    CID_AUTOGAIN,
    Ioctl,
    fourcc_code,
    fourcc_text,
    get_control,
    open_ioctl,
    set_control,
)
from stripescan.drivers.session.session_format import PIXEL_FORMATS

SELECT_TIMEOUT_ENV = "OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT"

EXPOSURE_STEP_US = 100.0  # the unit of V4L2_CID_EXPOSURE_ABSOLUTE
V4L2_EXPOSURE_MANUAL = 1  # a V4L2_CID_EXPOSURE_AUTO menu value
MAX_BUFFERS = 10  # OpenCV's MAX_V4L_BUFFERS

_BYTES_PER_PIXEL = {"GREY": 1, "YUYV": 2, "BGR3": 3}

# Beyond the frames that can sit in the queue, one may have been in exposure at the switch and
# one more may straddle it; a frame still stale after that means the clocks disagree.
_SPARE_STALE_FRAMES = 2

# A frame stamped later than now by more than this was not stamped with CLOCK_MONOTONIC
# (CLOCK_REALTIME is decades ahead), and the stale-frame rule would pass every frame.
_CLOCK_SLACK_NS = 1_000_000_000


def image_from_raw(raw: np.ndarray, width: int, height: int, pixel_format: str) -> np.ndarray:
    """The image of a raw buffer (any shape, e.g. 1 x N): H x W uint8 luma for GREY or YUYV,
    H x W x 3 uint8 (B, G, R) for BGR3.

    The line stride is the buffer size divided by ``height``: drivers may pad lines, and a
    remainder shorter than one byte per line is trailing padding.
    """
    data = np.asarray(raw)
    if data.dtype != np.uint8:
        raise CameraError(f"raw {pixel_format} buffer: expected uint8 bytes, found {data.dtype}")
    data = data.reshape(-1)
    line = width * _BYTES_PER_PIXEL[pixel_format]
    stride = data.size // height
    if stride < line:
        raise CameraError(
            f"raw {pixel_format} buffer: expected at least {line * height} bytes for "
            f"{width}x{height}, found {data.size}"
        )
    lines = data[: stride * height].reshape(height, stride)[:, :line]
    if pixel_format == "BGR3":
        return np.ascontiguousarray(lines.reshape(height, width, 3))
    # YUYV is Y0 U Y1 V: the luma samples are the even bytes.
    luma = lines if pixel_format == "GREY" else lines[:, 0::2]
    return np.ascontiguousarray(luma)


@dataclass(frozen=True)
class _Request:
    """What configure() asked for, kept to reapply on every reopen."""

    width: int
    height: int
    pixel_format: str
    exposure_us: float


class V4L2Camera(Camera):
    """A V4L2 camera (``/dev/videoN``, a ``/dev/v4l/by-id|by-path`` name, or an index).

    ``open_attempts`` bounds the release-and-reopen attempts after a failed grab, spaced by
    ``reopen_delay_s`` (a replugged USB camera needs about a second to reappear).
    ``read_timeout_s`` is the longest wait for one frame, rounded up to whole seconds (see the
    module docstring: it is process-wide and fixed at the first wait). After
    ``lighting_changed`` the next grab discards at least ``stale_frames`` frames, then every
    frame whose timestamp minus the exposure precedes the switch. ``buffer_size`` is the number
    of V4L2 buffers (1 keeps the queue, and so the latency, shortest). ``gain`` (the driver's
    raw V4L2_CID_GAIN value), ``auto_gain`` and ``frame_rate`` (fps) are set, and read back,
    when given, and left as the driver has them when None; a laser scanner wants auto gain off,
    as it wants manual exposure, so that a laser frame and its ambient frame are taken alike.
    Auto gain is set through the V4L2 control itself (OpenCV has no property for it), on a
    descriptor of its own (``control_ioctl`` opens one; a stand-in in tests), before the gain.
    ``capture_factory`` stands in for ``cv2.VideoCapture`` in tests.
    """

    def __init__(
        self,
        camera_id: str,
        device: str | os.PathLike[str] | int,
        *,
        open_attempts: int = 3,
        read_timeout_s: float = 2.0,
        stale_frames: int = 1,
        buffer_size: int = 1,
        reopen_delay_s: float = 1.0,
        gain: float | None = None,
        auto_gain: bool | None = None,
        frame_rate: float | None = None,
        capture_factory: Callable[[Any, int], Any] = cv2.VideoCapture,
        control_ioctl: Callable[[str], tuple[Ioctl, Callable[[], None]]] = open_ioctl,
    ) -> None:
        super().__init__(camera_id)
        if isinstance(device, bool) or not isinstance(device, str | os.PathLike | int):
            raise ValueError(f"device must be a path or an index, got {device!r}")
        if isinstance(device, int) and device < 0:
            raise ValueError(f"device index must be >= 0, got {device}")
        if open_attempts < 0:
            raise ValueError(f"open_attempts must be >= 0, got {open_attempts}")
        if not read_timeout_s > 0:
            raise ValueError(f"read_timeout_s must be > 0 (s), got {read_timeout_s}")
        if stale_frames < 0:
            raise ValueError(f"stale_frames must be >= 0, got {stale_frames}")
        if not 1 <= buffer_size <= MAX_BUFFERS:
            raise ValueError(f"buffer_size must be 1 to {MAX_BUFFERS}, got {buffer_size}")
        if not reopen_delay_s >= 0:
            raise ValueError(f"reopen_delay_s must be >= 0 (s), got {reopen_delay_s}")
        if gain is not None and not (math.isfinite(gain) and gain >= 0):
            raise ValueError(f"gain must be a finite number >= 0 (the driver's units), got {gain}")
        if frame_rate is not None and not (math.isfinite(frame_rate) and frame_rate > 0):
            raise ValueError(f"frame_rate must be > 0 (fps), got {frame_rate}")
        self._gain, self._auto_gain, self._frame_rate = gain, auto_gain, frame_rate
        self._control_ioctl = control_ioctl
        self.device = device if isinstance(device, int) else os.fspath(device)
        self._open_attempts = open_attempts
        self._select_timeout_s = max(1, math.ceil(read_timeout_s))
        self._stale_frames = stale_frames
        self._buffer_size = buffer_size
        self._reopen_delay_s = reopen_delay_s
        self._capture_factory = capture_factory
        self._capture: Any = None
        self._request: _Request | None = None
        self._settings: CameraSettings | None = None
        self._switch_ns: int | None = None
        self._pending: tuple[int, int] | None = None  # (seq, t_ns) of the grabbed frame
        self._seq = 0

    @property
    def name(self) -> str:
        """The device as given, with the node it resolves to now when that differs."""
        path = self._path()
        real = os.path.realpath(path)
        return path if real == path else f"{path} (-> {real})"

    @property
    def settings(self) -> CameraSettings | None:
        """The settings read back by the last configure(), None before it."""
        return self._settings

    def open(self) -> None:
        """Open the device; CameraError naming it (and why, when that can be told) on failure."""
        if self._capture is not None:
            return
        self._set_select_timeout()
        self._capture = self._open_capture()
        # A fresh capture has OpenCV's defaults (RGB conversion, auto exposure): configure()
        # must follow every open.
        self._request = None
        self._settings = None
        self._seq = 0
        self._pending = None
        self._switch_ns = None

    def close(self) -> None:
        """Release the device (idempotent); settings are forgotten."""
        self._release()
        self._request = None
        self._settings = None
        self._pending = None

    def configure(
        self, *, width: int, height: int, pixel_format: str, exposure_us: float
    ) -> CameraSettings:
        """Ask for a size (pixels), GREY or YUYV, and a manual exposure (µs); read all back."""
        self._require_open()
        request = _Request(width, height, pixel_format, exposure_us)
        self._check_request(request)
        self._settings = self._apply(request)
        self._request = request
        return self._settings

    def lighting_changed(self, laser: int, t_ns: int) -> None:
        """Mark frames exposed before ``t_ns`` (monotonic ns) stale; ``laser`` is not needed."""
        self._switch_ns = t_ns if self._switch_ns is None else max(self._switch_ns, t_ns)

    def grab(self) -> None:
        """Dequeue the next fresh frame and note its timestamp; stale frames are dropped here."""
        self._require_open()
        settings = self._require_configured()
        self._pending = None
        seq, t_ns = self._grab_one()
        if self._switch_ns is not None:
            # Drivers stamp the start or the end of a frame (V4L2_BUF_FLAG_TSTAMP_SRC_*); taking
            # the whole exposure off either is early enough to never keep a mixed frame.
            exposure_ns = round(settings.exposure_us * 1000)
            limit = self._stale_frames + self._buffer_size + _SPARE_STALE_FRAMES
            discarded = 0
            while discarded < self._stale_frames or t_ns - exposure_ns < self._switch_ns:
                discarded += 1
                if discarded > limit:
                    raise CameraError(
                        f"{self.name}: still stale after discarding {limit} frames: the last, "
                        f"stamped {t_ns} ns, began exposing before the switch at "
                        f"{self._switch_ns} ns; are the driver's timestamps CLOCK_MONOTONIC?"
                    )
                seq, t_ns = self._grab_one()
            self._switch_ns = None
        self._pending = (seq, t_ns)

    def retrieve(self) -> Frame:
        """Decode the grabbed frame into its image (luma, or B, G, R for BGR3)."""
        self._require_open()
        settings = self._require_configured()
        if self._pending is None:
            raise CameraError(f"{self.name}: retrieve() without a successful grab()")
        seq, t_ns = self._pending
        self._pending = None
        # OpenCV's V4L2 retrieveFrame() returns true whenever a grab succeeded, so a failure here
        # is not a disconnection to recover from.
        ok, raw = self._capture.retrieve()
        if not ok or raw is None:
            raise CameraError(f"{self.name}: retrieve() returned no image after a good grab()")
        try:
            image = image_from_raw(raw, settings.width, settings.height, settings.pixel_format)
        except CameraError as error:
            raise CameraError(f"{self.name}: {error}") from None
        return Frame(image, self.id, seq, t_ns, settings.exposure_us, realtime_of(t_ns))

    # --- opening and settings ---------------------------------------------------------------

    def _path(self) -> str:
        return f"/dev/video{self.device}" if isinstance(self.device, int) else self.device

    def _set_select_timeout(self) -> None:
        value = str(self._select_timeout_s)
        previous = os.environ.get(SELECT_TIMEOUT_ENV)
        if previous is not None and previous != value:
            warnings.warn(
                f"{SELECT_TIMEOUT_ENV} was {previous!r}, now {value!r}: OpenCV reads it once per "
                "process, at the first wait for a frame, so an earlier value may stay in force",
                RuntimeWarning,
                stacklevel=3,
            )
        os.environ[SELECT_TIMEOUT_ENV] = value

    def _open_capture(self) -> Any:
        capture = self._capture_factory(self.device, cv2.CAP_V4L2)
        if capture.isOpened():
            return capture
        capture.release()
        raise CameraError(f"{self.name}: cannot open: {self._why_not_open()}")

    def _why_not_open(self) -> str:
        path = self._path()
        if not os.path.exists(path):
            return "no such device node (unplugged, or another name?)"
        if not os.access(path, os.R_OK | os.W_OK):
            return "permission denied (is the user in the 'video' group?)"
        return "OpenCV's V4L2 backend refused it (busy, or not a video capture node)"

    def _check_request(self, request: _Request) -> None:
        if request.pixel_format == "MJPG":
            raise CameraConfigError(
                f"{self.name}: pixel_format 'MJPG' refused: its lossy block compression smears "
                f"the grey levels stripe centres are found from; use one of {PIXEL_FORMATS}"
            )
        if request.pixel_format not in PIXEL_FORMATS:
            raise CameraConfigError(
                f"{self.name}: pixel_format {request.pixel_format!r} refused: "
                f"only the lossless {PIXEL_FORMATS} are supported"
            )
        for field in ("width", "height"):
            value = getattr(request, field)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise CameraConfigError(
                    f"{self.name}: {field} must be a positive int, got {value!r}"
                )
        exposure_us = request.exposure_us
        if not (math.isfinite(exposure_us) and exposure_us >= EXPOSURE_STEP_US / 2):
            raise CameraConfigError(
                f"{self.name}: exposure_us must be at least one {EXPOSURE_STEP_US:g} µs step, "
                f"got {exposure_us!r}"
            )

    def _apply(self, request: _Request) -> CameraSettings:
        """Set every property (each set() checked), then read every one back."""
        steps = round(request.exposure_us / EXPOSURE_STEP_US)
        # Raw control values first, the format before the size (a size change restarts the
        # stream in the chosen format), manual exposure before the exposure value (drivers
        # refuse an absolute exposure while auto exposure is on).
        wanted = [
            ("CAP_PROP_MODE", cv2.CAP_PROP_MODE, 0),
            ("CAP_PROP_FOURCC", cv2.CAP_PROP_FOURCC, fourcc_code(request.pixel_format)),
            ("CAP_PROP_FRAME_WIDTH", cv2.CAP_PROP_FRAME_WIDTH, request.width),
            ("CAP_PROP_FRAME_HEIGHT", cv2.CAP_PROP_FRAME_HEIGHT, request.height),
            ("CAP_PROP_BUFFERSIZE", cv2.CAP_PROP_BUFFERSIZE, self._buffer_size),
            ("CAP_PROP_CONVERT_RGB", cv2.CAP_PROP_CONVERT_RGB, 0),
            ("CAP_PROP_AUTO_EXPOSURE", cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_EXPOSURE_MANUAL),
            ("CAP_PROP_EXPOSURE", cv2.CAP_PROP_EXPOSURE, steps),
        ]
        if self._frame_rate is not None:
            wanted.append(("CAP_PROP_FPS", cv2.CAP_PROP_FPS, self._frame_rate))
        if self._auto_gain is not None:
            self._set_auto_gain(self._auto_gain)
        if self._gain is not None:
            wanted.append(("CAP_PROP_GAIN", cv2.CAP_PROP_GAIN, self._gain))
        for name, prop, value in wanted:
            if not self._capture.set(prop, value):
                raise self._mismatch(name, value, self._capture.get(prop), refused=True)
        exposure_us = request.exposure_us
        for name, prop, value in wanted:
            got = self._capture.get(prop)
            if prop == cv2.CAP_PROP_EXPOSURE:
                exposure_us = got * EXPOSURE_STEP_US
                # The driver keeps whole 100 µs steps; more than one step away is a clamp.
                if abs(exposure_us - request.exposure_us) > EXPOSURE_STEP_US:
                    raise self._mismatch(name, value, got)
            elif prop == cv2.CAP_PROP_FPS:
                # The driver takes its nearest frame interval; 1 % off is another rate.
                if abs(got - value) > 0.01 * value:
                    raise self._mismatch(name, value, got)
            elif got != value:
                raise self._mismatch(name, value, got)
        return CameraSettings(request.width, request.height, request.pixel_format, exposure_us)

    def _set_auto_gain(self, on: bool) -> None:
        """Set V4L2_CID_AUTOGAIN and read it back; CameraConfigError naming the device when
        the camera has no such control or keeps another value."""
        try:
            ioctl, close = self._control_ioctl(self._path())
        except OSError as error:
            raise CameraConfigError(f"{self.name}: auto_gain: cannot open the device for its "
                                    f"controls ({error.strerror or error})") from error  # fmt: skip
        try:
            set_control(ioctl, CID_AUTOGAIN, int(on))
            got = get_control(ioctl, CID_AUTOGAIN)
        except OSError as error:
            reason = (
                "the camera has no auto gain control"
                if error.errno == errno.EINVAL
                else (error.strerror or str(error))
            )
            raise CameraConfigError(f"{self.name}: auto_gain: asked for {on}, {reason}") from error
        finally:
            close()
        if bool(got) != on:
            raise CameraConfigError(f"{self.name}: auto_gain: asked for {on}, reads back {got}")

    def _mismatch(
        self, name: str, asked: float, got: float, *, refused: bool = False
    ) -> CameraConfigError:
        if name == "CAP_PROP_FOURCC":
            asked_text, got_text = repr(fourcc_text(asked)), repr(fourcc_text(got))
        elif name == "CAP_PROP_EXPOSURE":
            asked_text = f"{asked:g} (x {EXPOSURE_STEP_US:g} µs)"
            got_text = f"{got:g} (x {EXPOSURE_STEP_US:g} µs)"
        else:
            asked_text, got_text = f"{asked:g}", f"{got:g}"
        how = "refused (set() returned False) and reads back" if refused else "reads back"
        return CameraConfigError(f"{self.name}: {name}: asked for {asked_text}, {how} {got_text}")

    # --- grabbing and recovering ------------------------------------------------------------

    def _grab_one(self) -> tuple[int, int]:
        """Grab one frame, reopening on failure; return its (seq, t_ns)."""
        if not self._capture.grab():
            self._reopen_and_grab()
        t_ns = self._timestamp_ns()
        seq = self._seq
        self._seq += 1
        return seq, t_ns

    def _reopen_and_grab(self) -> None:
        request = self._request
        reason = "grab() failed"
        for _ in range(self._open_attempts):
            self._release()
            time.sleep(self._reopen_delay_s)
            try:
                self._capture = self._open_capture()
                self._apply(request)
            except CameraError as error:
                reason = str(error)
                continue
            if self._capture.grab():
                return
            reason = "grab() failed after reopening"
        self._release()
        raise CameraDisconnected(
            f"{self.name}: no frame after {self._open_attempts} reopen attempts "
            f"(last failure: {reason})"
        )

    def _timestamp_ns(self) -> int:
        t_ms = self._capture.get(cv2.CAP_PROP_POS_MSEC)
        if not t_ms > 0:
            raise CameraError(f"{self.name}: the frame has no kernel timestamp (POS_MSEC {t_ms})")
        # V4L2 stamps in whole µs (a struct timeval): round there, not to the ns.
        t_ns = round(t_ms * 1000.0) * 1000
        ahead = t_ns - time.monotonic_ns()
        if ahead > _CLOCK_SLACK_NS:
            raise CameraError(
                f"{self.name}: frame stamped {ahead / 1e9:.3f} s ahead of time.monotonic_ns(): "
                "the driver does not use CLOCK_MONOTONIC, so stale frames cannot be told apart"
            )
        return t_ns

    def _release(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def _require_open(self) -> None:
        if self._capture is None:
            raise CameraError(f"{self.name}: not open")

    def _require_configured(self) -> CameraSettings:
        if self._settings is None:
            raise CameraError(f"{self.name}: configure() it before grabbing")
        return self._settings
