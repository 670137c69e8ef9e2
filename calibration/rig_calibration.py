"""The calibration of the sensor rig and its file ``rig.yaml``: the cameras, their poses in the
sensor frame, the laser planes and the hand–eye transform.

Frames: the sensor frame is the rig's own (mm); ``T_sensor_cam[k]`` maps points in camera k's
optical frame to the sensor frame, ``T_flange_sensor`` maps the sensor frame to the robot's
flange frame. Layout of rig.yaml (lengths in mm; poses as position + quaternion x, y, z, w, or
in the suite's other pose forms, ``stripescan.utils.yaml_fields``)::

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
      intensity: red             # optional (grey): how a colour frame gives the stripe
      regions:                   # optional: where in each camera's image the stripe can be
        cam0: {polygon: [[u, v], [u, v], [u, v]]}
    T_flange_sensor: {position_mm: [x, y, z], quaternion_xyzw: [qx, qy, qz, qw]}

``intensity`` and ``regions`` are ``calibration.laser_imaging``'s; a file that has them is
format version 2, one without them version 1, and both are read.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike

from stripescan.utils.transforms import (
    RIGID_EXPECTED,
    UNIT_TOLERANCE,
    invert,
    is_rigid,
    matrix_to_pose,
)
from stripescan.utils.validation import FieldError, is_finite_real, is_int
from stripescan.utils.yaml_fields import FieldReader
from stripescan.utils.yaml_text import write_yaml

from .camera_info import read_camera_info, write_camera_info
from .camera_model import FISHEYE, CameraModel
from .laser_imaging import (
    HalfPlaneRegion,
    ImageRegion,
    Intensity,
    PolygonRegion,
    read_intensity,
    read_region,
)
from .rectification import Rectification, stereo_rectification

RIG_YAML = "rig.yaml"
"""The rig file's name in a session's calibration folder and in a rig folder."""

FORMAT_VERSION = 2
_PLAIN_FORMAT_VERSION = 1  # the version of a file without intensities or regions
STRIPE_ORIENTATIONS = ("vertical", "horizontal")

# save_rig_calibration writes each camera to "<name>.yaml" beside rig.yaml, so a name must be a
# plain file name: no separators, no leading dot (hidden files, "..").
_FILE_SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
FILE_NAME_EXPECTED = "a plain name usable in file names (letters, digits, _ . -; not first . or -)"


def is_file_name(name: object) -> bool:
    """Whether ``name`` is a camera name a file can be named by: no path in it."""
    return isinstance(name, str) and _FILE_SAFE_NAME.fullmatch(name) is not None


_TOP_KEYS = ("format_version", "name", "cameras", "lasers", "T_flange_sensor", "stripe_orientation")
_LASER_KEYS = ("id", "normal", "offset_mm", "intensity", "regions")


def _frozen_transform(field: str, T: ArrayLike) -> np.ndarray:
    """A read-only float64 copy of a rigid 4x4 transform."""
    T = np.array(T, dtype=np.float64)
    if not is_rigid(T):
        raise FieldError(field, RIGID_EXPECTED, T.tolist())
    T.flags.writeable = False
    return T


@dataclass(frozen=True, eq=False)
class LaserPlane:
    """The light plane of one laser line diode: {x : normal · x = offset_mm}, x in the sensor
    frame in mm. ``normal`` is a unit (3,) vector (stored as a read-only float64 copy); ``id``
    is the diode's number on the laser board, >= 0 (-1 means all lasers off elsewhere).

    How its stripe shows in the images: ``intensity``, the grey level a colour frame gives
    it, and ``regions``, camera name → the image region outside which its stripe cannot be
    (a camera without one is searched whole); stored as a read-only mapping.
    """

    id: int
    normal: np.ndarray
    offset_mm: float
    intensity: Intensity = field(default_factory=Intensity)
    regions: Mapping[str, ImageRegion] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not is_int(self.id) or self.id < 0:
            raise FieldError("id", "an integer >= 0", self.id)
        normal = np.array(self.normal, dtype=np.float64)
        if normal.shape != (3,) or not np.all(np.isfinite(normal)):
            raise FieldError("normal", "a finite (3,) vector", normal.tolist())
        norm = float(np.linalg.norm(normal))
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            raise FieldError(
                "normal", f"a unit vector (norm 1 ± {UNIT_TOLERANCE:g})", f"norm {norm:.9g}"
            )
        if not is_finite_real(self.offset_mm):
            raise FieldError("offset_mm", "a finite number", self.offset_mm)
        if not isinstance(self.intensity, Intensity):
            raise FieldError("intensity", "an Intensity", repr(self.intensity))
        for camera, region in self.regions.items():
            if not isinstance(camera, str) or not isinstance(
                region, PolygonRegion | HalfPlaneRegion
            ):
                raise FieldError(f"regions.{camera}", "an image region", repr(region))
        object.__setattr__(self, "regions", MappingProxyType(dict(self.regions)))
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
class RigCalibration:
    """The calibration of a laser-stripe sensor rig, as rig.yaml holds it.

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
            raise FieldError("name", "a non-empty string", self.name)
        cameras = tuple(self.cameras)
        if not cameras or not all(isinstance(c, CameraModel) for c in cameras):
            raise FieldError("cameras", "one or more cameras (CameraModel)", repr(cameras))
        names = [camera.name for camera in cameras]
        for k, name in enumerate(names):
            if not is_file_name(name):
                raise FieldError(f"cameras[{k}].name", FILE_NAME_EXPECTED, name)
            if name in names[:k]:
                raise FieldError(f"cameras[{k}].name", "a name no other camera has", name)
        # OpenCV calibrates and rectifies a stereo pair of fisheye lenses or of standard ones.
        if len(cameras) >= 2 and (cameras[0].distortion_model == FISHEYE) != (
            cameras[1].distortion_model == FISHEYE
        ):
            lens = "equidistant" if cameras[0].distortion_model == FISHEYE else "not equidistant"
            raise FieldError(
                "cameras[1].distortion_model",
                f"a model like cameras[0]'s ({lens}), for the stereo pair",
                cameras[1].distortion_model,
            )
        if len(self.T_sensor_cam) != len(cameras):
            raise FieldError(
                "T_sensor_cam",
                f"one transform per camera ({len(cameras)})",
                f"{len(self.T_sensor_cam)} transforms",
            )
        transforms = tuple(
            _frozen_transform(f"T_sensor_cam[{k}]", T) for k, T in enumerate(self.T_sensor_cam)
        )
        lasers = tuple(self.lasers)
        if not all(isinstance(laser, LaserPlane) for laser in lasers):
            raise FieldError("lasers", "laser planes (LaserPlane)", repr(lasers))
        ids = [laser.id for laser in lasers]
        for k, laser_id in enumerate(ids):
            if laser_id in ids[:k]:
                raise FieldError(f"lasers[{k}].id", "an id no other laser has", laser_id)
            for camera in lasers[k].regions:
                if camera not in names:
                    expected = f"a camera of the rig ({', '.join(names)})"
                    raise FieldError(f"lasers[{k}].regions.{camera}", expected, camera)
        if self.stripe_orientation not in STRIPE_ORIENTATIONS:
            raise FieldError(
                "stripe_orientation",
                f"one of {', '.join(STRIPE_ORIENTATIONS)}",
                self.stripe_orientation,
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


def _read_camera(item: FieldReader, folder: Path) -> tuple[CameraModel, np.ndarray]:
    """One camera entry: its camera_info file (a path relative to ``folder`` and inside it,
    whose camera_name must be the entry's name) and its T_sensor_cam."""
    name = item.text("name")
    relative = item.text("camera_info")
    if Path(relative).is_absolute() or ".." in Path(relative).parts:
        item.fail(
            "camera_info", "a path relative to the rig file's folder, inside it", repr(relative)
        )
    try:
        camera = read_camera_info(folder / relative)
    except FileNotFoundError:
        item.fail("camera_info", "an existing camera_info file", f"{relative!r}, not in {folder}")
    if camera.name != name:
        item.fail("name", f"the camera_name of {relative} ({camera.name!r})", repr(name))
    return camera, item.pose("T_sensor_cam")


def load_rig_calibration(path: str | os.PathLike[str]) -> RigCalibration:
    """Read rig.yaml and the camera_info files it names (relative to its folder).

    Any problem raises FieldError naming the file (rig.yaml, or the camera_info file) and the
    field path inside it.
    """
    path = Path(path)
    top = FieldReader.load(path, _TOP_KEYS)
    top.format_version(FORMAT_VERSION, oldest=_PLAIN_FORMAT_VERSION)
    cameras = [
        _read_camera(item, path.parent)
        for item in top.items("cameras", ("name", "camera_info", "T_sensor_cam"))
    ]
    return top.build(
        None,
        RigCalibration,
        name=top.text("name"),
        cameras=tuple(camera for camera, _ in cameras),
        T_sensor_cam=tuple(T for _, T in cameras),
        lasers=read_lasers(top),
        T_flange_sensor=top.pose("T_flange_sensor"),
        stripe_orientation=top.text("stripe_orientation", default="vertical"),
    )


def read_lasers(top: FieldReader) -> tuple[LaserPlane, ...]:
    """The ``lasers`` list of a rig.yaml-like mapping: id, normal, offset_mm, and optionally
    intensity and regions, per laser."""
    return tuple(
        item.build(
            None,
            LaserPlane,
            id=item.integer("id"),
            normal=item.numbers("normal", (3,)),
            offset_mm=item.number("offset_mm"),
            intensity=read_intensity(item, "intensity"),
            regions=_read_regions(item),
        )
        for item in top.items("lasers", _LASER_KEYS)
    )


def _read_regions(item: FieldReader) -> dict[str, ImageRegion]:
    """A laser's ``regions``: camera name → region (none when absent)."""
    if not item.has("regions"):
        return {}
    regions = item.child("regions")
    return {str(camera): read_region(regions.child(camera)) for camera in regions.data}


def _pose_node(T: np.ndarray) -> dict[str, list[float]]:
    position, quaternion = matrix_to_pose(T)
    return {
        "position_mm": [float(v) for v in position],
        "quaternion_xyzw": [float(v) for v in quaternion],
    }


def rig_calibration_writer(rig: RigCalibration) -> Callable[[Path], None]:
    """A function that saves ``rig`` into a calibration folder (its ``rig.yaml`` and camera
    files), for a session writer to call before the session appears."""
    return lambda folder: save_rig_calibration(rig, Path(folder) / RIG_YAML)


def save_rig_calibration(rig: RigCalibration, path: str | os.PathLike[str]) -> None:
    """Write ``rig`` to ``path`` (rig.yaml) and each camera to ``<name>.yaml`` beside it, the
    first two cameras with their stereo rectification (``calibration.rectification``) as ROS
    stereo_image_proc reads it.

    Each file is written atomically, the camera files first, so that rig.yaml never names a
    file not yet written. The folder is created if missing.
    """
    path = Path(path)
    file_names = [f"{camera.name}.yaml" for camera in rig.cameras]
    if path.name in file_names:
        raise ValueError(f"{path}: a camera's camera_info file would have the rig file's name")
    path.parent.mkdir(parents=True, exist_ok=True)
    rectifications: list[Rectification | None] = [None] * len(rig.cameras)
    if len(rig.cameras) >= 2:
        T_cam0_cam1 = invert(rig.T_sensor_cam[0]) @ rig.T_sensor_cam[1]
        pair = stereo_rectification(rig.cameras[0], rig.cameras[1], T_cam0_cam1)
        rectifications[:2] = pair or (None, None)
    for camera, file_name, rectification in zip(
        rig.cameras, file_names, rectifications, strict=True
    ):
        write_camera_info(camera, path.parent / file_name, rectification)
    lasers = []
    for laser in rig.lasers:
        node: dict = {
            "id": laser.id,
            "normal": [float(v) for v in laser.normal],
            "offset_mm": laser.offset_mm,
        }
        if laser.intensity != Intensity():
            node["intensity"] = laser.intensity.to_yaml()
        if laser.regions:
            node["regions"] = {name: region.to_yaml() for name, region in laser.regions.items()}
        lasers.append(node)
    plain = all(set(node) == {"id", "normal", "offset_mm"} for node in lasers)
    document = {
        "format_version": _PLAIN_FORMAT_VERSION if plain else FORMAT_VERSION,
        "name": rig.name,
        "stripe_orientation": rig.stripe_orientation,
        "cameras": [
            {"name": camera.name, "camera_info": file_name, "T_sensor_cam": _pose_node(T)}
            for camera, file_name, T in zip(rig.cameras, file_names, rig.T_sensor_cam, strict=True)
        ],
        "lasers": lasers,
        "T_flange_sensor": _pose_node(rig.T_flange_sensor),
    }
    write_yaml(path, document)
