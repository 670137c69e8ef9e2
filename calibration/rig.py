"""The sensor rig and its file ``rig.yaml``: cameras, laser planes and the hand–eye transform.

Frames: the sensor frame is the rig's own (mm); ``T_sensor_cam[k]`` maps points in camera k's
optical frame to the sensor frame, ``T_flange_sensor`` maps the sensor frame to the robot's
flange frame. Layout of rig.yaml (lengths in mm, poses as position + quaternion x, y, z, w; a
pose may instead be given as ``matrix``, a 4x4 list of rows)::

    format_version: 1
    name: sim-rig
    stripe_orientation: vertical
    cameras:
    - name: cam0
      camera_info: cam0.yaml     # relative to rig.yaml's folder, and inside it
      T_sensor_cam: {position_mm: [x, y, z], quaternion_xyzw: [qx, qy, qz, qw]}
    lasers:
    - id: 0
      normal: [nx, ny, nz]       # unit, in the sensor frame
      offset_mm: 12.5            # the plane is {x : normal . x = offset_mm}
    T_flange_sensor: {position_mm: [x, y, z], quaternion_xyzw: [qx, qy, qz, qw]}
"""

from __future__ import annotations

import numbers
import os
import re
from collections.abc import Hashable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike

from .camera import CameraModel
from .camera_info import read_camera_info, write_camera_info, write_text_atomic
from .errors import FieldChecker, child, load_yaml
from .transforms import is_rigid, matrix_to_pose, pose_to_matrix, rigidity_residuals

FORMAT_VERSION = 1
STRIPE_ORIENTATIONS = ("vertical", "horizontal")
UNIT_TOLERANCE = 1e-6
RIGID_TOLERANCE = 1e-6

# save_rig writes each camera to "<name>.yaml" beside rig.yaml, so a name must be a plain file
# name: no separators, no leading dot (hidden files, "..").
_FILE_SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
_POSE_KEYS = ("position_mm", "quaternion_xyzw", "matrix")
_RIGID_EXPECTED = (
    f"a rigid transform (R^T R = I within {RIGID_TOLERANCE:g}, det R = +1, last row 0 0 0 1)"
)


def _is_unit(vector: np.ndarray) -> bool:
    return abs(float(np.linalg.norm(vector)) - 1.0) <= UNIT_TOLERANCE


def _require_unit(check: FieldChecker, field: str, vector: np.ndarray, what: str) -> None:
    """Fail ``field`` unless ``vector`` has unit norm."""
    if not _is_unit(vector):
        check.fail(
            field,
            f"{what} (norm 1 ± {UNIT_TOLERANCE:g})",
            got=f"norm {np.linalg.norm(vector):.9g}",
        )


def _first_duplicate(items: Iterable[Hashable]) -> Hashable | None:
    seen: set[Hashable] = set()
    for item in items:
        if item in seen:
            return item
        seen.add(item)
    return None


def _frozen_transform(field: str, T: ArrayLike) -> np.ndarray:
    """A read-only float64 copy of a rigid 4x4 transform."""
    T = np.array(T, dtype=np.float64)
    if not is_rigid(T, RIGID_TOLERANCE):
        raise ValueError(f"{field}: expected {_RIGID_EXPECTED}, got {T.tolist()}")
    T.flags.writeable = False
    return T


@dataclass(frozen=True, eq=False)
class LaserPlane:
    """The light plane of one laser line diode: {x : normal · x = offset_mm}, x in the sensor
    frame in mm. ``normal`` is a unit (3,) vector (stored as a read-only float64 copy); ``id``
    is the diode's number on the laser board, >= 0 (-1 means all lasers off elsewhere)."""

    id: int
    normal: np.ndarray
    offset_mm: float

    def __post_init__(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, int | np.integer) or self.id < 0:
            raise ValueError(f"id: expected an integer >= 0, got {self.id!r}")
        normal = np.array(self.normal, dtype=np.float64)
        if normal.shape != (3,) or not np.all(np.isfinite(normal)) or not _is_unit(normal):
            raise ValueError(
                f"normal: expected a finite unit (3,) vector (norm 1 ± {UNIT_TOLERANCE:g}), "
                f"got {normal.tolist()}"
            )
        offset = self.offset_mm
        is_number = isinstance(offset, numbers.Real) and not isinstance(offset, bool)
        if not (is_number and np.isfinite(offset)):
            raise ValueError(f"offset_mm: expected a finite number, got {offset!r}")
        normal.flags.writeable = False
        object.__setattr__(self, "id", int(self.id))
        object.__setattr__(self, "normal", normal)
        object.__setattr__(self, "offset_mm", float(self.offset_mm))

    def signed_distance(self, points_sensor: ArrayLike) -> np.ndarray:
        """Signed distance (mm) of points (..., 3) in the sensor frame (mm) from the plane,
        positive on the side ``normal`` points to; shape (...)."""
        points = np.asarray(points_sensor, dtype=np.float64)
        if points.shape[-1:] != (3,):
            raise ValueError(f"points_sensor: expected shape (..., 3), got {points.shape}")
        return points @ self.normal - self.offset_mm


@dataclass(frozen=True, eq=False)
class Rig:
    """A calibrated laser-stripe sensor.

    ``T_sensor_cam[k]`` (4x4) maps points in ``cameras[k]``'s optical frame to the sensor frame;
    ``T_flange_sensor`` (4x4, hand–eye) maps the sensor frame to the flange frame; both in mm.
    ``stripe_orientation`` is "vertical" (stripes run top to bottom: one stripe centre per image
    row) or "horizontal" (one centre per image column). Sequences are stored as tuples and
    matrices as read-only float64 copies. Camera names are unique file names, laser ids unique.
    """

    name: str
    cameras: tuple[CameraModel, ...]
    T_sensor_cam: tuple[np.ndarray, ...]
    lasers: tuple[LaserPlane, ...]
    T_flange_sensor: np.ndarray
    stripe_orientation: str = "vertical"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        cameras = tuple(self.cameras)
        if not cameras or not all(isinstance(c, CameraModel) for c in cameras):
            raise ValueError(f"cameras: expected one or more CameraModel, got {cameras!r}")
        names = [camera.name for camera in cameras]
        if (duplicate := _first_duplicate(names)) is not None:
            raise ValueError(f"cameras: expected unique names, got {duplicate!r} twice")
        for name in names:
            if not _FILE_SAFE_NAME.fullmatch(name):
                raise ValueError(f"cameras: expected names usable as file names, got {name!r}")
        if len(self.T_sensor_cam) != len(cameras):
            raise ValueError(
                f"T_sensor_cam: expected one transform per camera ({len(cameras)}), "
                f"got {len(self.T_sensor_cam)}"
            )
        transforms = tuple(
            _frozen_transform(f"T_sensor_cam[{k}]", T) for k, T in enumerate(self.T_sensor_cam)
        )
        lasers = tuple(self.lasers)
        if not all(isinstance(laser, LaserPlane) for laser in lasers):
            raise ValueError(f"lasers: expected LaserPlane, got {lasers!r}")
        if (duplicate := _first_duplicate(laser.id for laser in lasers)) is not None:
            raise ValueError(f"lasers: expected unique ids, got {duplicate} twice")
        if self.stripe_orientation not in STRIPE_ORIENTATIONS:
            raise ValueError(
                f"stripe_orientation: expected one of {', '.join(STRIPE_ORIENTATIONS)}, "
                f"got {self.stripe_orientation!r}"
            )
        object.__setattr__(self, "cameras", cameras)
        object.__setattr__(self, "T_sensor_cam", transforms)
        object.__setattr__(self, "lasers", lasers)
        object.__setattr__(
            self, "T_flange_sensor", _frozen_transform("T_flange_sensor", self.T_flange_sensor)
        )

    def camera(self, name: str) -> int:
        """Index of the camera called ``name``; KeyError if there is none."""
        for k, camera in enumerate(self.cameras):
            if camera.name == name:
                return k
        known = ", ".join(camera.name for camera in self.cameras)
        raise KeyError(f"no camera {name!r} in rig {self.name!r} (cameras: {known})")

    def T_flange_cam(self, k: int) -> np.ndarray:
        """4x4 transform (mm) from camera k's optical frame to the flange frame."""
        return self.T_flange_sensor @ self.T_sensor_cam[k]


def _read_pose(check: FieldChecker, field: str, value: Any) -> np.ndarray:
    """A pose node: position_mm + quaternion_xyzw, or a rigid 4x4 matrix."""
    node = check.mapping(field, value, required=(), optional=_POSE_KEYS)
    if "matrix" in node:
        if len(node) > 1:
            check.fail(
                field,
                "either matrix or position_mm with quaternion_xyzw, not both",
                got=f"the keys {', '.join(node)}",
            )
        T = check.numbers(child(field, "matrix"), node["matrix"], (4, 4))
        if not is_rigid(T, RIGID_TOLERANCE):
            orthonormality, det, last_row = rigidity_residuals(T)
            check.fail(
                child(field, "matrix"),
                _RIGID_EXPECTED,
                got=f"max |R^T R - I| = {orthonormality:.3g}, det R = {det:.6g}, "
                f"last row {T[3].tolist()}",
            )
        return T
    # Reported only now, so that a lone matrix is not told it lacks a position.
    node = check.mapping(field, value, required=("position_mm", "quaternion_xyzw"))
    position = check.numbers(child(field, "position_mm"), node["position_mm"], (3,))
    quaternion = check.numbers(child(field, "quaternion_xyzw"), node["quaternion_xyzw"], (4,))
    _require_unit(check, child(field, "quaternion_xyzw"), quaternion, "a unit quaternion")
    return pose_to_matrix(position, quaternion)


def _read_camera(check: FieldChecker, folder: Path, field: str, value: Any) -> CameraModel:
    """The camera_info file named at ``field``, a path relative to ``folder`` and inside it."""
    relative = check.string(field, value)
    if Path(relative).is_absolute() or ".." in Path(relative).parts:
        check.fail(field, "a path relative to the rig file's folder, inside it", got=repr(relative))
    try:
        return read_camera_info(folder / relative)
    except FileNotFoundError:
        check.fail(field, "an existing camera_info file", got=f"{relative!r}, not in {folder}")


def _read_cameras(
    check: FieldChecker, folder: Path, value: Any
) -> tuple[list[CameraModel], list[np.ndarray]]:
    entries = check.sequence("cameras", value)
    if not entries:
        check.fail("cameras", "one or more cameras", got="an empty list")
    cameras: list[CameraModel] = []
    transforms: list[np.ndarray] = []
    for k, entry in enumerate(entries):
        field = child("cameras", k)
        node = check.mapping(field, entry, required=("name", "camera_info", "T_sensor_cam"))
        name = check.string(child(field, "name"), node["name"])
        if not _FILE_SAFE_NAME.fullmatch(name):
            check.fail(child(field, "name"), "a file name (letters, digits, _ . -)", got=repr(name))
        if name in (camera.name for camera in cameras):
            check.fail(child(field, "name"), "a name no other camera has", got=repr(name))
        camera = _read_camera(check, folder, child(field, "camera_info"), node["camera_info"])
        if camera.name != name:
            check.fail(
                child(field, "name"),
                f"the camera_name of {node['camera_info']} ({camera.name!r})",
                got=repr(name),
            )
        cameras.append(camera)
        transforms.append(_read_pose(check, child(field, "T_sensor_cam"), node["T_sensor_cam"]))
    return cameras, transforms


def _read_lasers(check: FieldChecker, value: Any) -> list[LaserPlane]:
    lasers: list[LaserPlane] = []
    for k, entry in enumerate(check.sequence("lasers", value)):
        field = child("lasers", k)
        node = check.mapping(field, entry, required=("id", "normal", "offset_mm"))
        laser_id = check.integer(child(field, "id"), node["id"], minimum=0)
        if laser_id in (laser.id for laser in lasers):
            check.fail(child(field, "id"), "an id no other laser has", got=laser_id)
        normal = check.numbers(child(field, "normal"), node["normal"], (3,))
        _require_unit(check, child(field, "normal"), normal, "a unit vector")
        offset = check.number(child(field, "offset_mm"), node["offset_mm"])
        lasers.append(LaserPlane(laser_id, normal, offset))
    return lasers


def load_rig(path: str | os.PathLike[str]) -> Rig:
    """Read rig.yaml and the camera_info files it names (relative to its folder).

    Any problem raises CalibrationFileError naming the file (rig.yaml, or the camera_info file)
    and the field path inside it.
    """
    path = Path(path)
    check = FieldChecker(path)
    document = check.mapping(
        "",
        load_yaml(path),
        required=("format_version", "name", "cameras", "lasers", "T_flange_sensor"),
        optional=("stripe_orientation",),
    )
    if check.integer("format_version", document["format_version"]) != FORMAT_VERSION:
        check.fail("format_version", str(FORMAT_VERSION), got=repr(document["format_version"]))
    name = check.string("name", document["name"])
    orientation = document.get("stripe_orientation", "vertical")
    if orientation not in STRIPE_ORIENTATIONS:
        check.fail(
            "stripe_orientation", f"one of {', '.join(STRIPE_ORIENTATIONS)}", got=repr(orientation)
        )
    cameras, transforms = _read_cameras(check, path.parent, document["cameras"])
    lasers = _read_lasers(check, document["lasers"])
    T_flange_sensor = _read_pose(check, "T_flange_sensor", document["T_flange_sensor"])
    return Rig(name, tuple(cameras), tuple(transforms), tuple(lasers), T_flange_sensor, orientation)


def _pose_node(T: np.ndarray) -> dict[str, list[float]]:
    position, quaternion = matrix_to_pose(T)
    return {
        "position_mm": [float(v) for v in position],
        "quaternion_xyzw": [float(v) for v in quaternion],
    }


def save_rig(rig: Rig, path: str | os.PathLike[str]) -> None:
    """Write ``rig`` to ``path`` (rig.yaml) and each camera to ``<name>.yaml`` beside it.

    Each file is written atomically, the camera files first, so that rig.yaml never names a
    file not yet written. The folder is created if missing.
    """
    path = Path(path)
    file_names = [f"{camera.name}.yaml" for camera in rig.cameras]
    if path.name in file_names:
        raise ValueError(f"{path}: a camera's camera_info file would have the rig file's name")
    path.parent.mkdir(parents=True, exist_ok=True)
    for camera, file_name in zip(rig.cameras, file_names, strict=True):
        write_camera_info(camera, path.parent / file_name)
    document = {
        "format_version": FORMAT_VERSION,
        "name": rig.name,
        "stripe_orientation": rig.stripe_orientation,
        "cameras": [
            {"name": camera.name, "camera_info": file_name, "T_sensor_cam": _pose_node(T)}
            for camera, file_name, T in zip(rig.cameras, file_names, rig.T_sensor_cam, strict=True)
        ],
        "lasers": [
            {
                "id": laser.id,
                "normal": [float(v) for v in laser.normal],
                "offset_mm": laser.offset_mm,
            }
            for laser in rig.lasers
        ],
        "T_flange_sensor": _pose_node(rig.T_flange_sensor),
    }
    # Flow style for lists of numbers, block style above them, one line per list.
    text = yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=float("inf"))
    write_text_atomic(path, text)
