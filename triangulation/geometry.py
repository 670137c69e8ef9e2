"""Stripe centres to 3D: undistorted rays, the laser plane, and the camera → sensor → flange →
world chain.

A centre (u, v) in pixels of camera k becomes the unit ray of ``CameraModel.rays`` in the
camera's optical frame (mm), which meets the laser's light plane, given in the sensor frame,
at one point; ``T_sensor_cam[k]``, the hand–eye ``T_flange_sensor`` and the frame's pose
``T_world_flange`` carry it to the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stripescan.calibration.camera import CameraModel
from stripescan.calibration.rig import LaserPlane

# Rays closer than this to the laser plane's direction meet it at a point whose depth is
# too sensitive to the centre to use: at 2°, a 0.1 px error moves it ~29x as far as head-on.
MIN_INCIDENCE_DEG = 2.0


@dataclass(frozen=True)
class PlaneInCamera:
    """A laser plane {x : normal · x = offset_mm} in one camera's optical frame (mm)."""

    normal: np.ndarray
    offset_mm: float

    @classmethod
    def of(cls, plane: LaserPlane, T_sensor_cam: np.ndarray) -> PlaneInCamera:
        """The sensor-frame ``plane`` seen from the camera whose pose in the sensor frame is
        ``T_sensor_cam``: with x_s = R x_c + t, n · x_s = d becomes (Rᵀn) · x_c = d − n · t."""
        R, t = T_sensor_cam[:3, :3], T_sensor_cam[:3, 3]
        return cls(R.T @ plane.normal, float(plane.offset_mm - plane.normal @ t))


def intersect_rays(
    rays_cam: np.ndarray, plane: PlaneInCamera, min_incidence_deg: float = MIN_INCIDENCE_DEG
) -> np.ndarray:
    """Where unit rays (N, 3) from the camera centre meet the plane: points (N, 3), camera
    frame, mm. Rays within ``min_incidence_deg`` of the plane, or meeting it behind the
    camera, give nan."""
    along = rays_cam @ plane.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = plane.offset_mm / along
    usable = (np.abs(along) >= np.sin(np.radians(min_incidence_deg))) & (s > 0)
    return np.where(usable[:, None], rays_cam * s[:, None], np.nan)


def stripe_points(
    pixels: np.ndarray,
    camera: CameraModel,
    plane: PlaneInCamera,
    min_incidence_deg: float = MIN_INCIDENCE_DEG,
) -> np.ndarray:
    """Distorted pixel centres (N, 2) (u, v) of a stripe → its points (N, 3) on the laser
    plane in the camera frame (mm); nan where a ray cannot be used (see intersect_rays)."""
    if len(pixels) == 0:
        return np.empty((0, 3))
    return intersect_rays(camera.rays(pixels), plane, min_incidence_deg)


def mm_per_px(
    pixels: np.ndarray, camera: CameraModel, plane: PlaneInCamera, orientation: str
) -> np.ndarray:
    """How far (mm) each stripe point moves per pixel of error in its centre, across the stripe
    (along u for vertical stripes, v for horizontal): the geometry's error gain, (N,)."""
    step = np.array([0.5, 0.0] if orientation == "vertical" else [0.0, 0.5])
    ahead = stripe_points(pixels + step, camera, plane)
    behind = stripe_points(pixels - step, camera, plane)
    return np.linalg.norm(ahead - behind, axis=1)
