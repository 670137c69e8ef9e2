"""Stripe centres to 3D: undistorted rays, the laser plane, and the camera → sensor → flange →
world chain.

A centre (u, v) in pixels of camera k becomes the unit ray of ``CameraModel.rays`` in the
camera's optical frame (mm), which meets the laser's light plane, given in the sensor frame and
seen from the camera (``Plane.of(laser, T_sensor_cam[k])``), at one point
(``calibration.planes.points_on_plane``); ``T_sensor_cam[k]``, the hand–eye
``T_flange_sensor`` and the frame's pose ``T_world_flange`` carry it to the world frame.
"""

from __future__ import annotations

import numpy as np

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.planes import Plane, points_on_plane

# Rays closer than this to the laser plane's direction meet it at a point whose depth is
# too sensitive to the centre to use: at 2°, a 0.1 px error moves it ~29x as far as head-on.
MIN_INCIDENCE_DEG = 2.0


def mm_per_px(
    pixels: np.ndarray, camera: CameraModel, plane: Plane, orientation: str
) -> np.ndarray:
    """How far (mm) each stripe point on ``plane`` (the camera's frame) moves per pixel of
    error in its centre, across the stripe (along u for vertical stripes, v for horizontal):
    the geometry's error gain, (N,)."""
    step = np.array([0.5, 0.0] if orientation == "vertical" else [0.0, 0.5])
    ahead = points_on_plane(pixels + step, camera, plane, MIN_INCIDENCE_DEG)
    behind = points_on_plane(pixels - step, camera, plane, MIN_INCIDENCE_DEG)
    return np.linalg.norm(ahead - behind, axis=1)
