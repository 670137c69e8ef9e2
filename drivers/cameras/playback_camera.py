"""A camera that serves a recorded session's images, checking the rig's laser against the record.

Through the same interface as a real camera, the rig (or a test of it) replays a session: each
grab takes this camera's next recorded frame, refusing it when the laser the rig says is on is
not the one the frame was recorded with, since a stripe image under the wrong laser would be
triangulated against the wrong laser plane.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from stripescan.drivers.cameras.camera import (
    Camera,
    CameraConfigError,
    CameraError,
    CameraSettings,
    Frame,
    PlaybackExhausted,
    PlaybackMismatch,
)
from stripescan.drivers.session.session_format import CameraSpec, FrameRecord, SessionFormatError
from stripescan.drivers.session.session_reader import SessionReader
from stripescan.utils.validation import is_int


class PlaybackCamera(Camera):
    """Camera ``camera_id`` serving the recorded frames of ``source_camera`` (default the same).

    ``start_frame`` skips that many of this camera's recorded frames, to resume a recording that
    was cut off. ``Frame.seq`` is the frame's index among this camera's recorded frames, and
    ``t_ns`` and ``exposure_us`` are the recorded ones. The laser state is unknown until the rig
    reports one with ``lighting_changed``; grabbing before that is refused.
    """

    def __init__(
        self,
        camera_id: str,
        session: str | os.PathLike[str],
        *,
        source_camera: str | None = None,
        start_frame: int = 0,
    ) -> None:
        super().__init__(camera_id)
        if not is_int(start_frame) or start_frame < 0:
            raise ValueError(f"start_frame must be an int >= 0, got {start_frame!r}")
        self.session_path = Path(session)
        self.source_camera = camera_id if source_camera is None else source_camera
        self._start_frame = start_frame
        self._reader: SessionReader | None = None
        self._spec: CameraSpec | None = None
        self._records: tuple[FrameRecord, ...] = ()
        self._next = 0  # index into _records of the next frame to grab
        self._laser: int | None = None
        self._grabbed: tuple[int, FrameRecord] | None = None

    @property
    def session(self) -> SessionReader:
        """The session being played back (read when the camera is opened)."""
        return self._require_open()

    @property
    def remaining(self) -> int:
        """How many of this camera's recorded frames are still to be grabbed."""
        self._require_open()
        return len(self._records) - self._next

    @property
    def next_record(self) -> FrameRecord | None:
        """The recorded frame the next grab will serve, None past the end."""
        self._require_open()
        return self._records[self._next] if self._next < len(self._records) else None

    def resume_after(self, frames: int) -> None:
        """Skip ``frames`` more of the recorded frames: those the resumed session holds."""
        if not is_int(frames) or frames < 0:
            raise ValueError(f"frames must be an int >= 0, got {frames!r}")
        self._start_frame += frames

    def recorded_sweeps(self) -> int:
        """The sweeps of the session played back."""
        reader = self._reader or SessionReader(self.session_path)
        return len(reader.sweeps())

    def open(self) -> None:
        """Read the session; CameraError when it has no such camera or too few frames."""
        if self._reader is not None:
            return
        reader = SessionReader(self.session_path)
        specs = {spec.id: spec for spec in reader.cameras}
        if self.source_camera not in specs:
            raise CameraError(
                f"{self.session_path}: no camera {self.source_camera!r} recorded "
                f"(it has {', '.join(specs)})"
            )
        records = tuple(f for f in reader.frames if f.camera == self.source_camera)
        if self._start_frame > len(records):
            raise CameraError(
                f"{self.session_path}: start_frame {self._start_frame} is past the "
                f"{len(records)} recorded frames of camera {self.source_camera!r}"
            )
        self._reader, self._spec, self._records = reader, specs[self.source_camera], records
        self._next = self._start_frame
        self._laser = None
        self._grabbed = None

    def close(self) -> None:
        """Forget the session (idempotent)."""
        self._reader = None
        self._spec = None
        self._records = ()
        self._grabbed = None

    def configure(
        self, *, width: int, height: int, pixel_format: str, exposure_us: float
    ) -> CameraSettings:
        """Accept only the recorded size, format and exposure: other images cannot be made."""
        self._require_open()
        spec = self._spec
        asked = {"width": width, "height": height, "pixel_format": pixel_format}
        for field, value in asked.items():
            if value != getattr(spec, field):
                raise self._config_error(field, value, getattr(spec, field))
        if not math.isclose(exposure_us, spec.exposure_us, rel_tol=1e-9):
            raise self._config_error("exposure_us", exposure_us, spec.exposure_us)
        return CameraSettings(spec.width, spec.height, spec.pixel_format, spec.exposure_us)

    def lighting_changed(self, laser: int, t_ns: int) -> None:
        """Note the laser the rig says is now on (-1 = all off); recorded times are kept."""
        self._laser = laser

    def grab(self) -> None:
        """Take this camera's next recorded frame, unless its laser differs from the rig's."""
        self._require_open()
        self._grabbed = None
        if self._next >= len(self._records):
            raise PlaybackExhausted(
                f"{self.session_path}: no more recorded frames for camera "
                f"{self.source_camera!r} (all {len(self._records)} served)"
            )
        record = self._records[self._next]
        if self._laser != record.laser:
            rig = "none reported yet" if self._laser is None else str(self._laser)
            raise PlaybackMismatch(
                f"{self.session_path}: {record.file}: recorded with laser {record.laser}, "
                f"but the rig's laser is {rig}"
            )
        self._grabbed = (self._next, record)
        self._next += 1

    def retrieve(self) -> Frame:
        """Decode the grabbed frame's PNG: exactly the stored uint8 image. A frame that cannot
        be read (missing, damaged) is this camera failing, as a real one fails mid-stream."""
        reader = self._require_open()
        if self._grabbed is None:
            raise CameraError(f"{self.session_path}: retrieve() without a successful grab()")
        seq, record = self._grabbed
        self._grabbed = None
        try:
            image = reader.read_image(record)
        except SessionFormatError as error:
            raise CameraError(f"playback camera {self.id!r}: {error}") from error
        return Frame(image, self.id, seq, record.t_ns, record.exposure_us, record.t_realtime_ns)

    def _require_open(self) -> SessionReader:
        if self._reader is None:
            raise CameraError(f"playback camera {self.id!r} ({self.session_path}): not open")
        return self._reader

    def _config_error(self, field: str, asked: object, recorded: object) -> CameraConfigError:
        return CameraConfigError(
            f"{self.session_path}: camera {self.source_camera!r}: {field}: asked for {asked!r}, "
            f"but it was recorded with {recorded!r}"
        )
