"""Poses of the simulated sensor: look-at frames and the scan path of flange poses (mm)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from stripescan.utils.transforms import invert
from stripescan.utils.validation import FieldError
from stripescan.utils.yaml_fields import FieldReader


def look_at(
    position: np.ndarray, target: np.ndarray, x_hint: np.ndarray, roll_deg: float = 0.0
) -> np.ndarray:
    """The 4×4 frame at ``position`` whose +z points at ``target`` and whose +x lies as close to
    ``x_hint`` as it can, then turned by ``roll_deg`` about its own z (all in the parent frame)."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    y = np.cross(z, x_hint)
    if np.linalg.norm(y) < 1e-9:  # looking along the hint: any perpendicular x will do
        y = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = (
        np.column_stack([np.cross(y, z), y, z])
        @ Rotation.from_euler("z", roll_deg, degrees=True).as_matrix()
    )
    T[:3, 3] = position
    return T


# A sweep renders eight frames of a second or so: beyond this a scene is a typo, not a plan
# (a step of 1e-9 mm asked for 1.6 TiB of poses).
MAX_SWEEPS = 100_000


def _raster(path: FieldReader) -> list[np.ndarray]:
    """Sensor poses looking down at world -z, tilted by ``tilt_deg`` about world x (towards +y
    when positive), along rows parallel to world x, serpentine."""
    height = path.number("height_mm", positive=True)
    tilt = np.radians(path.number("tilt_deg", default=0.0, low=-60.0, high=60.0))
    view = np.array([0.0, np.sin(tilt), -np.cos(tilt)])
    x0, x1 = path.numbers("x_mm", (2,))
    step = path.number("step_mm", positive=True)
    rows = path.numbers("y_mm")
    if abs(x1 - x0) / step + 1 > MAX_SWEEPS:
        path.fail("step_mm", f"a step giving at most {MAX_SWEEPS} sweeps along x_mm", step)
    xs = np.arange(x0, x1 + 1e-9 * abs(x1 - x0) + 1e-9, step)
    poses = []
    for r, y in enumerate(rows):
        for x in xs if r % 2 == 0 else xs[::-1]:
            position = np.array([x, y, height])
            poses.append(look_at(position, position + view, np.array([1.0, 0.0, 0.0])))
    return poses


def _views(path: FieldReader) -> list[np.ndarray]:
    """Sensor poses given one by one as position, look-at point and roll about the view axis."""
    poses = []
    for view in path.items("views", allowed=("position_mm", "look_at_mm", "roll_deg")):
        position, target = view.numbers("position_mm", (3,)), view.numbers("look_at_mm", (3,))
        if np.linalg.norm(target - position) < 1e-6:
            view.fail("look_at_mm", "a point away from position_mm", list(target))
        poses.append(
            look_at(
                position, target, np.array([1.0, 0.0, 0.0]), view.number("roll_deg", default=0.0)
            )
        )
    return poses


def scan_path(
    source: Path, data: Mapping[str, Any], T_flange_sensor: np.ndarray
) -> list[np.ndarray]:
    """The flange poses ``T_world_flange`` (4×4, mm) of a scene's ``path`` mapping, in order.

    ``kind: raster`` takes ``height_mm``, ``x_mm: [start, stop]``, ``step_mm``, the rows
    ``y_mm: [...]`` and optionally ``tilt_deg``; ``kind: views`` takes a list of sensor views.
    """
    kind = FieldReader(source, data, "path").choice("kind", ("raster", "views"))
    if kind == "raster":
        sensor_poses = _raster(
            FieldReader(
                source, data, "path", ("kind", "height_mm", "tilt_deg", "x_mm", "step_mm", "y_mm")
            )
        )
    else:
        sensor_poses = _views(FieldReader(source, data, "path", ("kind", "views")))
    if not sensor_poses:
        raise FieldError("path", "at least one pose", "none", path=source)
    T_sensor_flange = invert(T_flange_sensor)
    return [T_world_sensor @ T_sensor_flange for T_world_sensor in sensor_poses]
