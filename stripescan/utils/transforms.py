"""Rigid transforms as 4x4 homogeneous matrices, and their on-disk pose form.

A transform ``T_a_b`` maps points in frame b to frame a: ``x_a = T_a_b @ [x_b, 1]``. On disk a
pose is a position (mm) and a unit quaternion (x, y, z, w), the scipy order.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

UNIT_TOLERANCE = 1e-6
"""How far from 1 the norm of a unit vector or quaternion given to the suite may be."""
RIGID_TOLERANCE = 1e-6
"""How far from rigid a given transform may be (each residual of :func:`rigidity_residuals`)."""
RIGID_EXPECTED = (
    f"a rigid transform (R^T R = I within {RIGID_TOLERANCE:g}, det R = +1, last row 0 0 0 1)"
)


def pose_to_matrix(position_mm: ArrayLike, quaternion_xyzw: ArrayLike) -> np.ndarray:
    """The 4x4 transform with translation ``position_mm`` (3,) and rotation ``quaternion_xyzw``.

    scipy normalises the quaternion; a caller that must reject non-unit ones checks first.
    """
    position = np.asarray(position_mm, dtype=np.float64)
    quaternion = np.asarray(quaternion_xyzw, dtype=np.float64)
    if position.shape != (3,):
        raise ValueError(f"position_mm: expected shape (3,), got {position.shape}")
    if quaternion.shape != (4,):
        raise ValueError(f"quaternion_xyzw: expected shape (4,), got {quaternion.shape}")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    T[:3, 3] = position
    return T


def matrix_to_pose(T: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) in T's length unit and unit quaternion (x, y, z, w) of a rigid 4x4 ``T``.

    The quaternion has w >= 0, so one rotation always gives the same four numbers.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T: expected shape (4, 4), got {T.shape}")
    quaternion = Rotation.from_matrix(T[:3, :3]).as_quat(canonical=True)
    return T[:3, 3].copy(), quaternion


def rigidity_residuals(T: ArrayLike) -> tuple[float, float, float]:
    """How far a 4x4 matrix is from rigid: (max |R^T R - I|, det R, max |last row - [0 0 0 1]|).

    ``T`` must have shape (4, 4).
    """
    T = np.asarray(T, dtype=np.float64)
    R = T[:3, :3]
    orthonormality = float(np.max(np.abs(R.T @ R - np.eye(3))))
    last_row = float(np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])))
    return orthonormality, float(np.linalg.det(R)), last_row


def is_rigid(T: ArrayLike, tol: float = RIGID_TOLERANCE) -> bool:
    """Whether ``T`` is a finite 4x4 rotation-plus-translation, each check within ``tol``.

    R^T R = I and a last row of 0 0 0 1 within ``tol``; det R > 0 then means det R = +1 within
    about 1.5 tol, and rules out reflections.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    orthonormality, det, last_row = rigidity_residuals(T)
    return orthonormality <= tol and det > 0.0 and last_row <= tol


def invert(T: ArrayLike) -> np.ndarray:
    """The inverse of a rigid 4x4 transform: ``T_b_a`` from ``T_a_b``.

    Uses R^T and -R^T t rather than a general inverse: for a rigid ``T`` it is the same
    transform, cheaper, and stays rigid to rounding.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T: expected shape (4, 4), got {T.shape}")
    R_inv = T[:3, :3].T
    inverse = np.eye(4)
    inverse[:3, :3] = R_inv
    inverse[:3, 3] = -R_inv @ T[:3, 3]
    return inverse


def transform_points(T: ArrayLike, points: ArrayLike) -> np.ndarray:
    """Points (N, 3) mapped by the 4x4 rigid transform ``T``: from its right frame to its left
    (``T_a_b`` takes points in frame b to frame a)."""
    T = np.asarray(T, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
