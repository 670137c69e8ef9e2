"""Rigid transforms as 4x4 matrices and their pose form (stripescan.utils.transforms)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stripescan.utils.transforms import (
    invert,
    is_rigid,
    matrix_to_pose,
    pose_to_matrix,
    transform_points,
)


def test_pose_matrix_round_trip_and_canonical_quaternion():
    rng = np.random.default_rng(3)
    for quaternion in Rotation.random(50, random_state=rng).as_quat():
        position = rng.uniform(-1000.0, 1000.0, 3)
        T = pose_to_matrix(position, quaternion)
        assert is_rigid(T)
        position_back, quaternion_back = matrix_to_pose(T)
        np.testing.assert_array_equal(position_back, position)
        assert quaternion_back[3] >= 0.0
        # q and -q are one rotation: compare up to sign.
        sign = np.sign(quaternion @ quaternion_back)
        np.testing.assert_allclose(quaternion_back, sign * quaternion, atol=1e-12)


def test_pose_to_matrix_by_hand():
    # 90 degrees about z: x -> y.
    T = pose_to_matrix([1.0, 2.0, 3.0], [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(T @ [1.0, 0.0, 0.0, 1.0], [1.0, 3.0, 3.0, 1.0], atol=1e-15)


def test_invert():
    T = pose_to_matrix([10.0, -20.0, 30.0], Rotation.from_euler("xyz", [0.3, -1.2, 2.0]).as_quat())
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-14)
    np.testing.assert_allclose(invert(T), np.linalg.inv(T), atol=1e-12)


@pytest.mark.parametrize(
    "T",
    [
        np.diag([1.0, 1.0, -1.0, 1.0]),  # a reflection
        np.diag([1.0 + 1e-5, 1.0, 1.0, 1.0]),  # a scale
        np.vstack([np.eye(4)[:3], [0.0, 0.0, 1e-3, 1.0]]),  # not affine
        np.full((4, 4), np.nan),
        np.eye(3),
    ],
)
def test_is_rigid_rejects(T):
    assert not is_rigid(T)


def test_is_rigid_accepts_within_tolerance():
    assert is_rigid(np.diag([1.0 + 1e-7, 1.0, 1.0, 1.0]))


def test_transform_points_is_the_matrix_product():
    T = pose_to_matrix([5.0, -3.0, 100.0], Rotation.from_euler("xyz", [0.2, 0.4, -1.0]).as_quat())
    points = np.random.default_rng(1).uniform(-500.0, 500.0, (10, 3))
    homogeneous = np.column_stack((points, np.ones(10))) @ T.T
    np.testing.assert_allclose(transform_points(T, points), homogeneous[:, :3], atol=1e-12)
