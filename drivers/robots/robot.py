"""One robot interface (as python-can's ``Bus`` is one bus interface): move the flange to a pose
and wait until it has settled there, with the poses the robot reports as a pose source.

A backend is a subclass of :class:`Robot`, chosen by name from :data:`ROBOT_BACKENDS`. Poses
are T_world_flange, x y z (mm) and qx qy qz qw, as everywhere in the drivers.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from stripescan.drivers.backends import Backends
from stripescan.drivers.pose_sources import Pose, PoseOutOfRange, PoseSource
from stripescan.drivers.robots.pose_stream import PoseStream
from stripescan.drivers.robots.robot_lines import RobotError, pose_fields
from stripescan.drivers.session.session_format import format_error, pose_problem
from stripescan.utils.opened import Opened
from stripescan.utils.validation import FieldError


def pose_distance(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """How far apart two poses are: (translation mm, rotation deg)."""
    translation = float(np.linalg.norm(np.subtract(a[:3], b[:3])))
    relative = Rotation.from_quat(a[3:]).inv() * Rotation.from_quat(b[3:])
    return translation, float(np.degrees(relative.magnitude()))


class Robot(Opened, ABC):
    """A robot arm carrying the sensor: open it (or use it as a context manager), then
    ``move_to`` a pose and ``wait_settled``.

    Settled means the reported flange pose has stayed within ``tolerance_mm`` and
    ``tolerance_deg`` of the target for ``settle_s`` (s) without a break; ``timeout_s`` (s)
    bounds the wait. ``poll_s`` (s) is how often the pose is looked at meanwhile.
    """

    def __init__(
        self,
        *,
        tolerance_mm: float = 0.5,
        tolerance_deg: float = 0.05,
        settle_s: float = 0.1,
        timeout_s: float = 30.0,
        poll_s: float = 0.01,
    ) -> None:
        for name, value in (
            ("tolerance_mm", tolerance_mm),
            ("tolerance_deg", tolerance_deg),
            ("timeout_s", timeout_s),
            ("poll_s", poll_s),
        ):
            if not value > 0:
                raise FieldError(name, "a positive number", value)
        if not settle_s >= 0:
            raise FieldError("settle_s", "a time >= 0 (s)", settle_s)
        self.tolerance_mm = tolerance_mm
        self.tolerance_deg = tolerance_deg
        self.settle_s = settle_s
        self.timeout_s = timeout_s
        self.poll_s = poll_s

    @property
    @abstractmethod
    def poses(self) -> PoseSource:
        """The flange poses the robot reports, on the frame clock (open while the robot is)."""

    @abstractmethod
    def open(self) -> None:
        """Connect; RobotError naming the robot when it cannot."""

    @abstractmethod
    def close(self) -> None:
        """Disconnect; calling it again, or on a robot never opened, does nothing."""

    @abstractmethod
    def move_to(self, pose: Sequence[float]) -> None:
        """Start moving the flange to ``pose``; returns once the robot has taken the command."""

    def wait_settled(self, target: Sequence[float]) -> Pose:
        """Wait until the flange has settled at ``target`` and return the pose it reports then;
        RobotError, naming how far off it was, after ``timeout_s``."""
        deadline = time.monotonic() + self.timeout_s
        since: float | None = None
        pose: Pose | None = None
        while True:
            now_ns = time.monotonic_ns()
            try:
                pose = self.poses.pose_at(now_ns)
            except PoseOutOfRange:
                pose = None
            if pose is not None:
                off_mm, off_deg = pose_distance(pose, target)
                if off_mm <= self.tolerance_mm and off_deg <= self.tolerance_deg:
                    since = now_ns if since is None else since
                    if (now_ns - since) / 1e9 >= self.settle_s:
                        return pose
                else:
                    since = None
            if time.monotonic() >= deadline:
                where = (
                    "no pose reported"
                    if pose is None
                    else (f"last {off_mm:.2f} mm and {off_deg:.3f} deg from it")
                )
                raise RobotError(
                    f"{self}: did not settle at {tuple(target)} within {self.timeout_s:g} s "
                    f"({where}; tolerance {self.tolerance_mm:g} mm, {self.tolerance_deg:g} deg "
                    f"for {self.settle_s:g} s)"
                )
            time.sleep(self.poll_s)


class TcpRobot(Robot):
    """A robot controller speaking the JSON-lines protocol at ``address`` (``host:port``):
    its pose stream (a :class:`PoseStream`, ``wait_s`` and ``clock_samples`` passed on) is
    :attr:`poses`, and ``move_to`` is a request on the same connection."""

    def __init__(
        self, address: str, *, wait_s: float = 1.0, clock_samples: int = 16, **options: float
    ) -> None:
        super().__init__(**options)
        self.stream = PoseStream(address, wait_s=wait_s, clock_samples=clock_samples)

    def __str__(self) -> str:
        return f"robot {self.stream.address}"

    @property
    def poses(self) -> PoseSource:
        return self.stream

    def open(self) -> None:
        self.stream.open()

    def close(self) -> None:
        self.stream.close()

    def move_to(self, pose: Sequence[float]) -> None:
        problem = pose_problem(tuple(pose))
        if problem is not None:
            raise format_error(f"{self} move_to", "pose", *problem)
        self.stream.request("move_to", **pose_fields(pose))


ROBOT_BACKENDS = Backends(
    "robot backend", Robot, {"tcp": "stripescan.drivers.robots.robot:TcpRobot"}
)
"""Backend name -> robot class; the constructor's keyword arguments are the rig file's
options."""
