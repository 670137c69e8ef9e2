"""Where the robot's flange was when a frame was taken: fixed, from a pose log, or from a session.

A pose is T_world_flange in the session's on-disk form, seven floats: position x, y, z (mm)
and the unit quaternion qx, qy, qz, qw. Times are integer nanoseconds on the frame clock
(CLOCK_MONOTONIC for V4L2 cameras, the recorded times for playback); a pose log written by a
robot controller on its own clock is shifted onto it by ``clock_offset_ns``.
"""

from __future__ import annotations

import csv
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from stripescan.drivers.session.session_format import POSE_COLUMNS, format_error, pose_problem
from stripescan.drivers.session.session_reader import SessionReader

Pose = tuple[float, float, float, float, float, float, float]

POSE_LOG_COLUMNS = ("t_ns", *POSE_COLUMNS)


class PoseOutOfRange(ValueError):
    """A frame time outside the span of the pose log: extrapolating a robot's motion is a guess."""


class PoseSource(ABC):
    """Gives T_world_flange (x y z mm, qx qy qz qw) at a frame time (ns)."""

    @abstractmethod
    def pose_at(self, t_ns: int) -> Pose:
        """The flange pose at ``t_ns`` (ns on the frame clock)."""


class FixedPose(PoseSource):
    """One pose for every frame: a robot holding still, or a sensor on a bench."""

    def __init__(self, pose: Sequence[float]) -> None:
        problem = pose_problem(pose)
        if problem is not None:
            raise format_error("fixed pose", "pose", *problem)
        self.pose: Pose = tuple(float(v) for v in pose)  # type: ignore[assignment]

    def pose_at(self, t_ns: int) -> Pose:
        return self.pose


class PoseLog(PoseSource):
    """Timestamped poses, interpolated to a frame time: positions linearly, rotations by SLERP.

    ``times_ns`` (N,) strictly increasing after ``clock_offset_ns`` is added; ``poses`` (N, 7).
    A time equal to a logged one returns that logged pose exactly (no rounding through the
    interpolation), so a recorded session's poses come back bit for bit.
    """

    def __init__(
        self,
        times_ns: Sequence[int],
        poses: Sequence[Sequence[float]],
        *,
        clock_offset_ns: int = 0,
        where: str = "pose log",
    ) -> None:
        times = np.asarray(times_ns, dtype=np.int64) + np.int64(clock_offset_ns)
        table = np.asarray(poses, dtype=np.float64)
        if times.ndim != 1 or len(times) == 0 or table.shape != (len(times), 7):
            raise format_error(
                where, "poses", "one or more rows of t_ns and 7 pose values", f"{table.shape}"
            )
        if np.any(np.diff(times) <= 0):
            row = int(np.argmax(np.diff(times) <= 0)) + 1
            raise format_error(
                where, "t_ns", "strictly increasing times", f"{times[row]} after {times[row - 1]}"
            )
        for row, pose in enumerate(table):
            problem = pose_problem(tuple(pose))
            if problem is not None:
                raise format_error(f"{where} row {row}", "pose", *problem)
        self.where = where
        self.times_ns = times
        self.poses = table
        # Relative times keep float64 exact to the ns for logs shorter than about 100 days.
        relative = (times - times[0]).astype(np.float64)
        self._slerp = Slerp(relative, Rotation.from_quat(table[:, 3:])) if len(times) > 1 else None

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
        header = tuple(rows[0]) if rows else ()
        if header != POSE_LOG_COLUMNS:
            raise format_error(f"{path} line 1", "header", ",".join(POSE_LOG_COLUMNS), repr(header))
        times, poses = [], []
        for number, row in enumerate(rows[1:], start=2):
            where = f"{path} line {number}"
            if len(row) != len(POSE_LOG_COLUMNS):
                raise format_error(where, "row", f"{len(POSE_LOG_COLUMNS)} fields", str(len(row)))
            try:
                times.append(int(row[0]))
            except ValueError:
                raise format_error(where, "t_ns", "an integer (ns)", repr(row[0])) from None
            try:
                values = [float(v) for v in row[1:]]
            except ValueError:
                raise format_error(where, "pose", "7 numbers", repr(row[1:])) from None
            if not all(math.isfinite(v) for v in values):
                raise format_error(where, "pose", "7 finite numbers", repr(row[1:]))
            poses.append(values)
        if not times:
            raise format_error(path, "rows", "at least one pose", "none")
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
        return cls(times, [by_time[t] for t in times], where=f"poses of session {reader.path}")

    def pose_at(self, t_ns: int) -> Pose:
        t = np.int64(t_ns)
        if t < self.times_ns[0] or t > self.times_ns[-1]:
            raise PoseOutOfRange(
                f"{self.where}: t_ns {t_ns} is outside the logged span "
                f"{self.times_ns[0]}..{self.times_ns[-1]} ns"
            )
        row = int(np.searchsorted(self.times_ns, t))
        if self.times_ns[row] == t:
            return tuple(float(v) for v in self.poses[row])  # type: ignore[return-value]
        before, after = self.times_ns[row - 1], self.times_ns[row]
        fraction = float(t - before) / float(after - before)
        position = (1 - fraction) * self.poses[row - 1, :3] + fraction * self.poses[row, :3]
        quaternion = self._slerp(float(t - self.times_ns[0])).as_quat(canonical=True)
        return tuple(float(v) for v in (*position, *quaternion))  # type: ignore[return-value]
