"""The robot's JSON-lines protocol over TCP: one JSON object per line, UTF-8, ``\\n``-terminated.

Robot → host, unprompted, at the robot's own rate: a pose, T_world_flange at the robot's time
``t_ns`` (ns on the robot's clock)::

    {"t_ns": 1734850000123456789, "position_mm": [x, y, z], "quaternion": [qx, qy, qz, qw]}

Host → robot, a request with an ``id`` the reply repeats:

- ``{"id": 1, "op": "clock"}`` → ``{"id": 1, "t_ns": …}``: the robot's clock now, for the host
  to measure the offset between the clocks from the round trip;
- ``{"id": 2, "op": "pose"}`` → ``{"id": 2, "t_ns": …, "position_mm": …, "quaternion": …}``:
  the pose now;
- ``{"id": 3, "op": "move_to", "position_mm": …, "quaternion": …}`` → ``{"id": 3, "ok": true}``
  once the motion is under way, or ``{"id": 3, "error": "why"}``.

A line with an ``id`` is a reply, any other a pose.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

from stripescan.drivers.pose_sources import Pose
from stripescan.drivers.session.session_format import format_error, pose_problem
from stripescan.utils.validation import is_int

REQUESTS = ("clock", "pose", "move_to")


class RobotError(RuntimeError):
    """The robot, or the line to it, failed; the message names the robot's address."""


def parse_address(address: str) -> tuple[str, int]:
    """``host:port`` as (host, port); ValueError naming what was expected."""
    host, _, port = str(address).rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"robot address: expected host:port (port 1-65535), got {address!r}")
    return host.strip("[]"), int(port)


def pose_fields(pose: Sequence[float]) -> dict[str, list[float]]:
    """A pose (x y z mm, qx qy qz qw) as the protocol's ``position_mm`` and ``quaternion``."""
    return {"position_mm": [float(v) for v in pose[:3]], "quaternion": [float(v) for v in pose[3:]]}


def encode(message: Mapping[str, Any]) -> bytes:
    """One message as its line."""
    return json.dumps(message, separators=(",", ":")).encode("utf-8") + b"\n"


def decode(line: bytes, where: str) -> dict[str, Any]:
    """One line as its message; a SessionFormatError naming ``where`` when it is not a JSON
    object."""
    try:
        message = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise format_error(where, "line", "a JSON object", f"{line[:80]!r} ({error})") from None
    if not isinstance(message, dict):
        raise format_error(where, "line", "a JSON object", repr(message)[:80])
    return message


def read_pose(message: Mapping[str, Any], where: str) -> tuple[int, Pose]:
    """A pose message's (t_ns, pose); a SessionFormatError naming ``where`` and the field."""
    t_ns = message.get("t_ns")
    if not is_int(t_ns):
        raise format_error(where, "t_ns", "an integer (ns on the robot's clock)", repr(t_ns))
    for field, size in (("position_mm", 3), ("quaternion", 4)):
        value = message.get(field)
        if not isinstance(value, list) or len(value) != size:
            raise format_error(where, field, f"a list of {size} numbers", repr(value))
    pose = (*message["position_mm"], *message["quaternion"])
    problem = pose_problem(pose)
    if problem is not None:
        raise format_error(where, "pose", *problem)
    return int(t_ns), tuple(float(v) for v in pose)  # type: ignore[return-value]
