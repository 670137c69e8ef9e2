"""One camera interface (as python-can's ``Bus``), its frames, settings and errors.

A backend is a subclass of :class:`Camera`, chosen by name from
:data:`~stripescan.drivers.cameras.camera_backends.CAMERA_BACKENDS`.

The grab/retrieve split exists for the rig: after switching a laser it calls ``grab()`` on both
cameras back to back and only then ``retrieve()`` on both, so that the two exposures are as
close in time as the cameras allow. ``grab()`` must therefore be cheap — it waits for the next
fresh frame and notes its timestamp, nothing more — and ``retrieve()`` does the decoding.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from stripescan.utils.opened import Opened


@dataclass(frozen=True)
class Frame:
    """One image from a camera.

    ``image`` is uint8, H x W single channel (the luma plane for YUYV), or H x W x 3 (B, G, R)
    for BGR3. ``seq`` counts the frames this camera took since it was opened, the discarded
    stale ones included. ``t_ns`` is the kernel capture timestamp in ns (V4L2:
    CLOCK_MONOTONIC, the clock of ``time.monotonic_ns()``; playback: the recorded ``t_ns``).
    ``t_realtime_ns`` is the same instant on CLOCK_REALTIME (ns since the Unix epoch), for
    lining frames up with other machines' logs; None when not known (the playback of a
    recording without it). ``exposure_us`` is in µs.
    """

    image: np.ndarray
    camera: str
    seq: int
    t_ns: int
    exposure_us: float
    t_realtime_ns: int | None = None


def realtime_of(monotonic_ns: int) -> int:
    """A CLOCK_MONOTONIC time on CLOCK_REALTIME (ns), by the two clocks' offset now: read
    between two monotonic readings, so the offset is off by at most their gap (µs)."""
    before = time.monotonic_ns()
    realtime = time.time_ns()
    after = time.monotonic_ns()
    return monotonic_ns + realtime - (before + after) // 2


@dataclass(frozen=True)
class CameraSettings:
    """A camera's settings as read back from the device (pixels, FourCC text, µs)."""

    width: int
    height: int
    pixel_format: str
    exposure_us: float


class CameraError(RuntimeError):
    """A camera failed; the message names the device."""


class CameraDisconnected(CameraError):
    """Reads kept failing after the bounded number of reopen attempts."""


class CameraConfigError(CameraError):
    """A setting was refused, or read back different from what was asked for."""


class PlaybackMismatch(CameraError):
    """The laser the rig says is on differs from the one the recorded frame was taken with."""


class PlaybackExhausted(CameraError):
    """There are no more recorded frames for this camera."""


class Camera(Opened, ABC):
    """A camera: open it (or use it as a context manager), configure it, then grab and retrieve.

    Call order: ``open()``, ``configure(...)``, then per image ``grab()`` and ``retrieve()`` (or
    ``read()`` for both); ``lighting_changed()`` whenever the rig switches a laser; ``close()``
    at the end (idempotent). ``grab()`` is cheap and ``retrieve()`` decodes (see the module
    docstring for why).
    """

    def __init__(self, camera_id: str) -> None:
        if not isinstance(camera_id, str) or not camera_id:
            raise ValueError(f"camera id must be a non-empty string, got {camera_id!r}")
        self.id = camera_id

    @abstractmethod
    def open(self) -> None:
        """Acquire the device (or recording); a failure raises CameraError naming it."""

    @abstractmethod
    def close(self) -> None:
        """Release the device; calling it again, or on a camera never opened, does nothing."""

    @abstractmethod
    def configure(
        self, *, width: int, height: int, pixel_format: str, exposure_us: float
    ) -> CameraSettings:
        """Apply size (pixels), a lossless pixel format and a manual exposure (µs).

        Returns the settings read back from the device; raises CameraConfigError when one is
        refused or reads back different.
        """

    @abstractmethod
    def lighting_changed(self, laser: int, t_ns: int) -> None:
        """Tell the camera the rig switched the lasers.

        The rig calls this right after the laser board acknowledged a switch: ``laser`` is the
        one now on (-1 = all off), ``t_ns`` is ``time.monotonic_ns()`` at the acknowledgement.
        Frames exposed before ``t_ns`` are stale and the next ``grab()`` skips them.
        """

    @abstractmethod
    def grab(self) -> None:
        """Take the next fresh frame into the driver, discarding stale ones; no decoding."""

    @abstractmethod
    def retrieve(self) -> Frame:
        """Decode the frame the last ``grab()`` took; CameraError if there is none."""

    def read(self) -> Frame:
        """``grab()`` then ``retrieve()``."""
        self.grab()
        return self.retrieve()

    def resume_after(self, frames: int) -> None:
        """Tell the camera, before ``open()``, that the session it records into already holds
        ``frames`` of its frames: the recording is resumed. A live camera goes on from now,
        whatever came before; a camera serving a recording skips what was already served."""
        return None

    def recorded_sweeps(self) -> int | None:
        """How many sweeps the camera can serve: None for a live camera, which serves as many
        as are asked for; a camera serving a recording serves its sweeps and no more."""
        return None
