"""The simulated sensor head: two cameras and three laser line projectors in the sensor frame.

The default head looks along sensor +z with the cameras 240 mm apart along sensor x and the
three laser sheets fanned about sensor y, so that stripes run down the images ("vertical").
Lengths in mm, angles in degrees.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from stripescan.calibration.camera_model import DISTORTION_MODELS, FISHEYE, CameraModel
from stripescan.calibration.laser_imaging import Intensity
from stripescan.calibration.rig_calibration import LaserPlane, RigCalibration
from stripescan.simulator.scan_path import look_at
from stripescan.utils.validation import FieldError
from stripescan.utils.yaml_fields import FieldReader


@dataclass(frozen=True, eq=False)
class LaserProjector:
    """A laser line projector: a sheet of light through ``origin`` (sensor frame, mm).

    The sheet lies in the plane with unit ``normal``; it leaves the origin around the unit
    ``direction`` (in the plane) within ±``fan_deg``/2. Across the sheet the light falls off as a
    Gaussian of standard deviation ``sheet_sigma_mm``. ``peak_dn`` is the grey level a white
    Lambertian surface facing the laser at 500 mm reaches on the sheet's centre line. The
    normal and direction are stored as unit vectors.
    """

    id: int
    origin: np.ndarray
    normal: np.ndarray
    direction: np.ndarray
    fan_deg: float = 70.0
    sheet_sigma_mm: float = 1.5
    peak_dn: float = 400.0

    def __post_init__(self) -> None:
        unit = {}
        for name in ("normal", "direction"):
            vector = np.asarray(getattr(self, name), dtype=np.float64)
            if vector.shape != (3,) or not np.linalg.norm(vector) > 0:
                raise FieldError(name, "a non-zero vector (3 numbers)", vector.tolist())
            unit[name] = vector / np.linalg.norm(vector)
        if abs(unit["normal"] @ unit["direction"]) > 1e-6:
            raise FieldError(
                "direction",
                "a direction in the sheet (perpendicular to normal)",
                unit["direction"].tolist(),
            )
        if not 1.0 <= self.fan_deg <= 179.0:
            raise FieldError("fan_deg", "a fan angle in [1, 179] degrees", self.fan_deg)
        for name in ("sheet_sigma_mm", "peak_dn"):
            if not getattr(self, name) > 0:
                raise FieldError(name, "a positive number", getattr(self, name))
        object.__setattr__(self, "origin", np.asarray(self.origin, dtype=np.float64))
        object.__setattr__(self, "normal", unit["normal"])
        object.__setattr__(self, "direction", unit["direction"])

    def plane(self) -> LaserPlane:
        return LaserPlane(
            id=self.id, normal=self.normal, offset_mm=float(self.normal @ self.origin)
        )


@dataclass(frozen=True, eq=False)
class SimulatedRig:
    """Cameras with their ``T_sensor_cam``, laser projectors and the hand–eye transform."""

    name: str
    cameras: tuple[CameraModel, ...]
    T_sensor_cam: tuple[np.ndarray, ...]
    lasers: tuple[LaserProjector, ...]
    T_flange_sensor: np.ndarray

    def calibration(self, intensity: Intensity | None = None) -> RigCalibration:
        """The true calibration of this head, as the rest of the suite reads it; ``intensity``
        is how its colour frames give each laser's stripe (None: grey frames)."""
        lasers = tuple(p.plane() for p in self.lasers)
        if intensity is not None:
            lasers = tuple(replace(laser, intensity=intensity) for laser in lasers)
        return RigCalibration(
            name=self.name,
            cameras=self.cameras,
            T_sensor_cam=self.T_sensor_cam,
            lasers=lasers,
            T_flange_sensor=self.T_flange_sensor,
            stripe_orientation="vertical",
        )


def _tilted_sheet(tilt_deg: float) -> tuple[list[float], list[float]]:
    """Normal and direction of a sheet containing sensor y, tilted by ``tilt_deg`` about y."""
    t = np.radians(tilt_deg)
    return [float(np.cos(t)), 0.0, float(-np.sin(t))], [float(np.sin(t)), 0.0, float(np.cos(t))]


DEFAULT_CAMERAS = (
    {"name": "cam0", "position_mm": [-120.0, 0.0, 0.0], "look_at_mm": [0.0, 0.0, 700.0]},
    {"name": "cam1", "position_mm": [120.0, 0.0, 0.0], "look_at_mm": [0.0, 0.0, 700.0]},
)
DEFAULT_LASERS = tuple(
    {"id": k, "origin_mm": [x, 0.0, 0.0], "normal": n, "direction": d}
    for k, (x, tilt) in enumerate(((-30.0, -15.0), (0.0, 0.0), (30.0, 15.0)))
    for n, d in [_tilted_sheet(tilt)]
)
DEFAULT_HAND_EYE = {"position_mm": [5.0, 40.0, 120.0], "rotation_deg": [1.0, -0.5, 2.0]}
DEFAULT_DISTORTION = [-0.08, 0.02, 0.0, 0.0, 0.0]


def _read_camera(item: FieldReader) -> tuple[CameraModel, np.ndarray]:
    # Without a model named, the coefficient count says which: 5 plumb_bob, 8 rational.
    by_count = {count: model for model, count in DISTORTION_MODELS.items() if model != FISHEYE}
    distortion = item.numbers("distortion", default=DEFAULT_DISTORTION)
    if item.has("distortion_model"):
        model = item.choice("distortion_model", tuple(DISTORTION_MODELS))
    else:
        model = by_count.get(len(distortion))
    if model is None or len(distortion) != DISTORTION_MODELS[model]:
        counts = ", ".join(f"{n} ({name})" for name, n in DISTORTION_MODELS.items())
        item.fail(
            "distortion", f"as many coefficients as the model takes: {counts}", list(distortion)
        )
    camera = CameraModel.from_fov(
        item.text("name"),
        int(item.number("width", default=640, positive=True)),
        int(item.number("height", default=480, positive=True)),
        item.number("hfov_deg", default=60.0, low=1.0, high=170.0),
        dist=distortion,
        distortion_model=model,
    )
    position = item.numbers("position_mm", (3,))
    target = item.numbers("look_at_mm", (3,))
    if np.linalg.norm(target - position) < 1e-6:
        item.fail("look_at_mm", "a point away from position_mm", list(target))
    return camera, look_at(position, target, x_hint=np.array([1.0, 0.0, 0.0]))


def _read_laser(item: FieldReader) -> LaserProjector:
    return item.build(
        None,
        LaserProjector,
        {"origin": "origin_mm"},
        id=item.integer("id"),
        origin=item.numbers("origin_mm", (3,)),
        normal=item.numbers("normal", (3,)),
        direction=item.numbers("direction", (3,)),
        fan_deg=item.number("fan_deg", default=70.0),
        sheet_sigma_mm=item.number("sheet_sigma_mm", default=1.5),
        peak_dn=item.number("peak_dn", default=400.0),
    )


def read_sim_rig(path: Path, data: Mapping[str, Any]) -> SimulatedRig:
    """The simulated head from a scene's ``rig`` mapping, defaults filling what is absent."""
    rig = FieldReader(path, data, "rig", allowed=("name", "cameras", "lasers", "T_flange_sensor"))
    cam_fields = (
        "name",
        "width",
        "height",
        "hfov_deg",
        "distortion",
        "distortion_model",
        "position_mm",
        "look_at_mm",
    )
    cameras = [_read_camera(c) for c in rig.items("cameras", cam_fields, default=DEFAULT_CAMERAS)]
    laser_fields = (
        "id",
        "origin_mm",
        "normal",
        "direction",
        "fan_deg",
        "sheet_sigma_mm",
        "peak_dn",
    )
    lasers = [
        _read_laser(item) for item in rig.items("lasers", laser_fields, default=DEFAULT_LASERS)
    ]
    return SimulatedRig(
        name=rig.text("name", default="sim-rig"),
        cameras=tuple(c for c, _ in cameras),
        T_sensor_cam=tuple(T for _, T in cameras),
        lasers=tuple(lasers),
        T_flange_sensor=rig.pose(
            "T_flange_sensor", default=DEFAULT_HAND_EYE, default_rotation_deg=(0, 0, 0)
        ),
    )
