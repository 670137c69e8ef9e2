"""Stereo rectification of a camera pair: the R and P of ROS camera_info files.

``R`` (3x3) turns a camera's optical frame into its rectified frame, in which both cameras'
image rows are epipolar lines; ``P`` (3x4) projects points of cam0's rectified frame (mm) into
the camera's rectified image (px). P's fourth column is [-fx' * baseline, 0, 0] for cam1 in a
side-by-side pair (px mm here; ROS files hold it in px m, see ``calibration.camera_info``), and
zero for cam0, so that ``stereo_image_proc`` reads the baseline from it. The pair is rectified
by OpenCV (``cv2.stereoRectify``, or ``cv2.fisheye.stereoRectify`` for equidistant cameras) with
zero disparity at infinity and every rectified pixel valid (alpha, or balance, 0), as ROS
camera_calibration does by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from stripescan.utils.transforms import invert
from stripescan.utils.validation import FieldError

from .camera_model import FISHEYE, CameraModel

# A rotation read from a file (printed to 17 digits) is orthonormal to about 1e-15; this allows
# the few digits a hand-edited or single-precision writer keeps.
_ROTATION_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class Rectification:
    """One camera's rectification: ``R`` 3x3 rotation (optical frame -> rectified frame) and
    ``P`` 3x4 projection (px; fourth column px mm), both stored as read-only float64 copies."""

    R: np.ndarray
    P: np.ndarray

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=np.float64)
        P = np.array(self.P, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise FieldError("R", "a finite 3x3 matrix", f"shape {R.shape}")
        if not (
            np.allclose(R @ R.T, np.eye(3), atol=_ROTATION_TOL)
            and abs(np.linalg.det(R) - 1.0) < _ROTATION_TOL
        ):
            raise FieldError("R", "a rotation (orthonormal, determinant 1)", R.tolist())
        projection = "a 3x4 projection [[fx, 0, cx, Tx], [0, fy, cy, Ty], [0, 0, 1, 0]]"
        if P.shape != (3, 4) or not np.all(np.isfinite(P)):
            raise FieldError("P", projection, f"shape {P.shape}")
        if P[2].tolist() != [0.0, 0.0, 1.0, 0.0] or not (P[0, 0] > 0.0 and P[1, 1] > 0.0):
            raise FieldError("P", f"{projection} with fx, fy > 0", P.tolist())
        for name, array in (("R", R), ("P", P)):
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    @classmethod
    def none(cls, camera: CameraModel) -> Rectification:
        """The rectification of a camera on its own: R the identity, P = [K | 0]."""
        return cls(np.eye(3), np.hstack([camera.K, np.zeros((3, 1))]))

    @property
    def baseline_mm(self) -> float:
        """The distance (mm) from cam0 to this camera along the rectified rows: -Tx / fx'."""
        return float(-self.P[0, 3] / self.P[0, 0])

    def pixels(self, camera: CameraModel, pixels: ArrayLike) -> np.ndarray:
        """``camera``'s distorted pixels (N, 2) -> pixels (N, 2) of its rectified image, as
        ``cv2.initUndistortRectifyMap`` maps them; nan where ``camera`` has no inverse."""
        xy = camera.undistort(pixels)
        rays = np.column_stack((xy, np.ones(len(xy)))) @ self.R.T
        projected = rays @ self.P[:, :3].T
        return projected[:, :2] / projected[:, 2:3]


def stereo_rectification(
    camera0: CameraModel, camera1: CameraModel, T_cam0_cam1: np.ndarray
) -> tuple[Rectification, Rectification] | None:
    """Both cameras' rectifications for the pair with x_cam0 = T_cam0_cam1 @ x_cam1 (mm), cam0
    defining the rectified image size; None for a pair that has no rectified images: one
    without a baseline, or with the baseline nearer cam0's optical axis than its image plane
    (the other camera in front or behind, the epipole in view), or cameras facing apart.

    Raises ValueError when one camera is equidistant and the other is not: OpenCV rectifies a
    pair of fisheye cameras or a pair of standard ones.
    """
    models = (camera0.distortion_model, camera1.distortion_model)
    if (models[0] == FISHEYE) != (models[1] == FISHEYE):
        raise ValueError(
            f"{camera0.name} and {camera1.name}: expected both equidistant or neither to "
            f"rectify the pair, got {models[0]} and {models[1]}"
        )
    T_cam0_cam1 = np.asarray(T_cam0_cam1, dtype=np.float64)
    T_cam1_cam0 = invert(T_cam0_cam1)
    rotation, translation = T_cam1_cam0[:3, :3].copy(), T_cam1_cam0[:3, 3:].copy()
    baseline_cam0 = T_cam0_cam1[:3, 3]
    if not np.linalg.norm(baseline_cam0[:2]) > abs(baseline_cam0[2]):
        return None
    size = (camera0.width, camera0.height)
    # Copies: OpenCV takes writable arrays, and the models' arrays are read-only.
    K0, d0, K1, d1 = camera0.K.copy(), camera0.dist.copy(), camera1.K.copy(), camera1.dist.copy()
    if models[0] == FISHEYE:
        R0, R1, P0, P1, _ = cv2.fisheye.stereoRectify(
            K0, d0, K1, d1, size, rotation, translation, cv2.CALIB_ZERO_DISPARITY, balance=0.0
        )
    else:
        R0, R1, P0, P1, *_ = cv2.stereoRectify(
            K0, d0, K1, d1, size, rotation, translation, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0
        )
    # Cameras facing apart leave OpenCV no common view: its focal length comes out <= 0.
    if not all(np.all(np.isfinite(P)) and P[0, 0] > 0.0 for P in (P0, P1)):
        return None
    return Rectification(R0, P0), Rectification(R1, P1)
