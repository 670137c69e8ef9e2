"""Where the robot's flange was when a frame was taken: fixed, from a pose log, or from a session.

A pose is T_world_flange in the session's on-disk form, seven floats: position x, y, z (mm)
and the unit quaternion qx, qy, qz, qw. Times are integer nanoseconds on the frame clock
(CLOCK_MONOTONIC for V4L2 cameras, the recorded times for playback); a pose log written by a
robot controller on its own clock is shifted onto it by ``clock_offset_ns``. A log that a
controller is still writing is followed as it grows (:class:`FollowedPoseLog`); a pose stream
over TCP is in :mod:`stripescan.drivers.robots.pose_stream`.
"""

from __future__ import annotations

import bisect
import csv
import math
import os
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from stripescan.drivers.session.session_format import POSE_COLUMNS, format_error, pose_problem
from stripescan.drivers.session.session_reader import SessionReader
from stripescan.utils.opened import Opened

Pose = tuple[float, float, float, float, float, float, float]

POSE_LOG_COLUMNS = ("t_ns", *POSE_COLUMNS)


class PoseOutOfRange(ValueError):
    """A frame time outside the span of the pose log: extrapolating a robot's motion is a guess."""


@dataclass(frozen=True)
class ClockOffset:
    """How a pose source's clock relates to the frame clock: ``offset_ns`` is the source's
    clock minus the frame clock (ns), so a pose stamped ``t`` belongs to frame time
    ``t - offset_ns``. ``method`` is "configured" (given in the rig file) or "measured" (by
    request and reply); a measured offset has the round trip of its best exchange
    (``round_trip_ns``, the bound on its error is half of it) and the number of exchanges."""

    offset_ns: int
    method: str
    round_trip_ns: int | None = None
    samples: int | None = None

    def record(self) -> dict[str, int | str]:
        """The session.yaml form: plain ints and strings, unmeasured fields left out."""
        entry: dict[str, int | str] = {"offset_ns": self.offset_ns, "method": self.method}
        if self.round_trip_ns is not None:
            entry["round_trip_ns"] = self.round_trip_ns
        if self.samples is not None:
            entry["samples"] = self.samples
        return entry


class PoseSource(Opened, ABC):
    """Gives T_world_flange (x y z mm, qx qy qz qw) at a frame time (ns).

    A context manager: ``open()`` connects to what it follows (nothing for a file read once),
    ``close()`` lets it go (idempotent).
    """

    @abstractmethod
    def pose_at(self, t_ns: int) -> Pose:
        """The flange pose at ``t_ns`` (ns on the frame clock)."""

    def open(self) -> None:
        """Connect to the robot or file followed; a source read whole at creation has none."""
        return None

    def close(self) -> None:
        """Let the robot or file go; calling it again does nothing."""
        return None

    def clock(self) -> ClockOffset | None:
        """The source's clock against the frame clock, for the session to record; None when
        the poses carry no clock of their own (a fixed pose, a recorded session's frames)."""
        return None

    def remeasure(self) -> ClockOffset | None:
        """Measure the clock offset again, now (a scan does at its end, to record the drift);
        None for a source whose offset is given rather than measured."""
        return None


class FixedPose(PoseSource):
    """One pose for every frame: a robot holding still, or a sensor on a bench."""

    def __init__(self, pose: Sequence[float]) -> None:
        problem = pose_problem(pose)
        if problem is not None:
            raise format_error("fixed pose", "pose", *problem)
        self.pose: Pose = tuple(float(v) for v in pose)  # type: ignore[assignment]

    def pose_at(self, t_ns: int) -> Pose:
        return self.pose


class PoseTrack:
    """Timestamped poses as they arrive, interpolated to a time: positions linearly, rotations
    by SLERP between the two poses around it.

    Times are ns on the track's own clock and strictly increasing; a time equal to a logged
    one returns that logged pose exactly (no rounding through the interpolation), so a
    recorded session's poses come back bit for bit. ``where`` names the source in errors.
    """

    def __init__(self, where: str) -> None:
        self.where = where
        self.times_ns: list[int] = []
        self.poses: list[Pose] = []

    def __len__(self) -> int:
        return len(self.times_ns)

    def append(self, t_ns: int, pose: Sequence[float], where: str | None = None) -> None:
        """Add the pose at ``t_ns``; ``where`` (default the track's name) names the row in
        errors: a time not after the last one, or a bad pose."""
        where = self.where if where is None else where
        if self.times_ns and t_ns <= self.times_ns[-1]:
            raise format_error(
                where, "t_ns", "strictly increasing times", f"{t_ns} after {self.times_ns[-1]}"
            )
        problem = pose_problem(tuple(pose))
        if problem is not None:
            raise format_error(where, "pose", *problem)
        self.times_ns.append(int(t_ns))
        self.poses.append(tuple(float(v) for v in pose))  # type: ignore[arg-type]

    def drop_before(self, t_ns: int) -> None:
        """Forget every pose older than the last one at or before ``t_ns``."""
        row = bisect.bisect_right(self.times_ns, t_ns) - 1
        if row > 0:
            del self.times_ns[:row]
            del self.poses[:row]

    def covers(self, t_ns: int) -> bool:
        """Whether ``t_ns`` lies within the poses so far."""
        return bool(self.times_ns) and self.times_ns[0] <= t_ns <= self.times_ns[-1]

    def pose_at(self, t_ns: int) -> Pose:
        """The pose at ``t_ns`` (ns on the track's clock); PoseOutOfRange outside its span."""
        if not self.covers(t_ns):
            span = f"{self.times_ns[0]}..{self.times_ns[-1]} ns" if self.times_ns else "nothing"
            raise PoseOutOfRange(f"{self.where}: t_ns {t_ns} is outside the logged span {span}")
        row = bisect.bisect_left(self.times_ns, t_ns)
        if self.times_ns[row] == t_ns:
            return self.poses[row]
        before, after = self.times_ns[row - 1], self.times_ns[row]
        return between(self.poses[row - 1], self.poses[row], (t_ns - before) / (after - before))


def between(a: Sequence[float], b: Sequence[float], fraction: float) -> Pose:
    """The pose ``fraction`` (0 … 1) of the way from pose ``a`` to pose ``b``: the position
    linearly, the rotation by SLERP (the quaternion with w >= 0)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    position = (1 - fraction) * a[:3] + fraction * b[:3]
    slerp = Slerp([0.0, 1.0], Rotation.from_quat([a[3:], b[3:]]))
    quaternion = slerp(fraction).as_quat(canonical=True)
    return tuple(float(v) for v in (*position, *quaternion))  # type: ignore[return-value]


class PoseLog(PoseSource):
    """Timestamped poses, all known up front, interpolated to a frame time (see PoseTrack).

    ``times_ns`` (N,) strictly increasing after ``clock_offset_ns`` is added; ``poses`` (N, 7).
    """

    def __init__(
        self,
        times_ns: Sequence[int],
        poses: Sequence[Sequence[float]],
        *,
        clock_offset_ns: int = 0,
        where: str = "pose log",
    ) -> None:
        table = np.asarray(poses, dtype=np.float64)
        if len(times_ns) == 0 or table.shape != (len(times_ns), 7):
            raise format_error(
                where, "poses", "one or more rows of t_ns and 7 pose values", f"{table.shape}"
            )
        self.clock_offset_ns = int(clock_offset_ns)
        self._clock: ClockOffset | None = ClockOffset(self.clock_offset_ns, "configured")
        self.track = PoseTrack(where)
        for row, (t_ns, pose) in enumerate(zip(times_ns, table, strict=True)):
            self.track.append(int(t_ns) + self.clock_offset_ns, pose, f"{where} row {row}")

    @classmethod
    def read_csv(cls, path: str | os.PathLike[str], *, clock_offset_ns: int = 0) -> PoseLog:
        """Read a CSV with the header ``t_ns,x,y,z,qx,qy,qz,qw`` (ns, mm, unit quaternion)."""
        path = Path(path)
        try:
            with open(path, encoding="utf-8", newline="") as handle:
                rows = list(csv.reader(handle))
        except OSError as error:
            raise format_error(path, "file", "a pose log", error.strerror) from error
        except UnicodeDecodeError as error:
            raise format_error(path, "file", "UTF-8 text", str(error)) from error
        check_log_header(f"{path} line 1", rows[0] if rows else [])
        parsed = [
            log_row(row, f"{path} line {number}") for number, row in enumerate(rows[1:], start=2)
        ]
        if not parsed:
            raise format_error(path, "rows", "at least one pose", "none")
        times, poses = zip(*parsed, strict=True)
        return cls(times, poses, clock_offset_ns=clock_offset_ns, where=str(path))

    @classmethod
    def from_session(cls, session: SessionReader | str | os.PathLike[str]) -> PoseLog:
        """The poses a recorded session was taken at, keyed by its frame times.

        Frames taken at the same time must share their pose (two cameras triggered together).
        """
        reader = session if isinstance(session, SessionReader) else SessionReader(session)
        by_time: dict[int, tuple[float, ...]] = {}
        for frame in reader.frames:
            known = by_time.setdefault(frame.t_ns, frame.pose)
            if known != frame.pose:
                raise format_error(
                    reader.path / frame.file,
                    "pose",
                    f"the pose of the other frame at t_ns {frame.t_ns}",
                    repr(frame.pose),
                )
        if not by_time:
            raise format_error(reader.path, "frames", "at least one recorded frame", "none")
        times = sorted(by_time)
        log = cls(times, [by_time[t] for t in times], where=f"poses of session {reader.path}")
        log._clock = None  # the poses are on the frame clock already
        return log

    def pose_at(self, t_ns: int) -> Pose:
        return self.track.pose_at(t_ns)

    def clock(self) -> ClockOffset | None:
        return self._clock


class FollowedPoseLog(PoseSource):
    """A pose log (the CSV of :meth:`PoseLog.read_csv`) that a robot controller is still
    appending to, read as it grows.

    A frame time beyond the last logged pose waits, re-reading the file every ``poll_s`` (s),
    until the log reaches it or ``wait_s`` (s) has passed (then PoseOutOfRange). A row being
    written (no line end yet) is read once it is whole.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        clock_offset_ns: int = 0,
        wait_s: float = 2.0,
        poll_s: float = 0.005,
    ) -> None:
        if not wait_s >= 0 or not poll_s > 0:
            raise ValueError("FollowedPoseLog: wait_s >= 0 and poll_s > 0 (s)")
        self.path = Path(path)
        self.clock_offset_ns = int(clock_offset_ns)
        self.wait_s = wait_s
        self.poll_s = poll_s
        self.track = PoseTrack(str(self.path))
        self._handle = None
        self._partial = b""
        self._line = 0

    def open(self) -> None:
        if self._handle is not None:
            return
        try:
            self._handle = open(self.path, "rb")  # noqa: SIM115 - held while following
        except OSError as error:
            raise format_error(self.path, "file", "a pose log", error.strerror) from error
        self._read_new()

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def clock(self) -> ClockOffset | None:
        return ClockOffset(self.clock_offset_ns, "configured")

    def pose_at(self, t_ns: int) -> Pose:
        if self._handle is None:
            raise RuntimeError(f"{self.path}: the followed pose log is not open")
        deadline = time.monotonic() + self.wait_s
        self._read_new()
        while not (self.track and self.track.times_ns[-1] >= t_ns) and time.monotonic() < deadline:
            time.sleep(self.poll_s)
            self._read_new()
        try:
            return self.track.pose_at(t_ns)
        except PoseOutOfRange as error:
            raise PoseOutOfRange(f"{error} (followed for {self.wait_s:g} s)") from None

    def _read_new(self) -> None:
        """Parse every whole line appended since the last read."""
        data = self._partial + self._handle.read()
        *lines, self._partial = data.split(b"\n")
        for raw in lines:
            self._line += 1
            where = f"{self.path} line {self._line}"
            try:
                row = next(csv.reader([raw.decode("utf-8")]))
            except UnicodeDecodeError as error:
                raise format_error(where, "row", "UTF-8 text", str(error)) from error
            if self._line == 1:
                check_log_header(where, row)
                continue
            t_ns, pose = log_row(row, where)
            self.track.append(t_ns + self.clock_offset_ns, pose, where)


def check_log_header(where: str, header: Sequence[str]) -> None:
    """Refuse a pose log whose first line (``where``) is not ``t_ns,x,y,z,qx,qy,qz,qw``."""
    if tuple(header) != POSE_LOG_COLUMNS:
        raise format_error(where, "header", ",".join(POSE_LOG_COLUMNS), repr(tuple(header)))


def log_row(row: Sequence[str], where: str) -> tuple[int, list[float]]:
    """One pose-log row's (t_ns, 7 pose values); a SessionFormatError naming ``where`` and the
    field when it is not an integer time and seven finite numbers."""
    if len(row) != len(POSE_LOG_COLUMNS):
        raise format_error(where, "row", f"{len(POSE_LOG_COLUMNS)} fields", str(len(row)))
    try:
        t_ns = int(row[0])
    except ValueError:
        raise format_error(where, "t_ns", "an integer (ns)", repr(row[0])) from None
    try:
        values = [float(v) for v in row[1:]]
    except ValueError:
        raise format_error(where, "pose", "7 numbers", repr(list(row[1:]))) from None
    if not all(math.isfinite(v) for v in values):
        raise format_error(where, "pose", "7 finite numbers", repr(list(row[1:])))
    return t_ns, values
