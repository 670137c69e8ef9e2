"""The geometry's error gain: how far a stripe point moves per pixel of error in its centre."""

from __future__ import annotations

import numpy as np
import pytest

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.planes import Plane
from stripescan.triangulation.geometry import mm_per_px

CAMERA = CameraModel.from_fov("cam0", 640, 480, 60.0, dist=[-0.08, 0.02, 0.001, -0.001, 0.0])


def test_error_gain_grows_with_range_squared_over_baseline():
    # Laser plane x = 120 mm beside the camera: a point at depth z moves about z² / (f b) per px.
    plane = Plane(np.array([1.0, 0.0, 0.0]), 120.0)
    f = CAMERA.K[0, 0]
    for z in (500.0, 1000.0):
        pixel = CAMERA.project(np.array([[120.0, 0.0, z]]))
        gain = mm_per_px(pixel, CAMERA, plane, "vertical")[0]
        assert gain == pytest.approx(np.hypot(z, 120.0) ** 2 / (f * 120.0), rel=0.1)
