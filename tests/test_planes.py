"""Rays to points: where a distorted camera's rays meet a plane, and a plane seen from another
frame (calibration.planes)."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.planes import Plane, intersect_rays, points_on_plane
from stripescan.calibration.rig_calibration import LaserPlane
from stripescan.triangulation.geometry import MIN_INCIDENCE_DEG
from stripescan.utils.transforms import pose_to_matrix, transform_points

CAMERA = CameraModel.from_fov("cam0", 640, 480, 60.0, dist=[-0.08, 0.02, 0.001, -0.001, 0.0])


def _plane_through(point: np.ndarray, normal: np.ndarray) -> LaserPlane:
    normal = normal / np.linalg.norm(normal)
    return LaserPlane(0, normal, float(normal @ point))


@settings(max_examples=40)
@given(
    st.floats(-150, 150), st.floats(-100, 100), st.floats(400, 1200),
    st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3),
)  # fmt: skip
def test_a_point_on_the_plane_comes_back_from_its_pixel(x, y, z, rotvec):
    # The camera sits in the sensor frame at some pose; the plane is given in the sensor frame.
    T_sensor_cam = pose_to_matrix([-120.0, 5.0, 2.0], Rotation.from_rotvec(rotvec).as_quat())
    point_cam = np.array([x, y, z])
    point_sensor = T_sensor_cam[:3, :3] @ point_cam + T_sensor_cam[:3, 3]
    plane = _plane_through(point_sensor, np.array([0.97, 0.05, 0.24]))
    pixel = CAMERA.project(point_cam[None])
    seen = Plane.of(plane, T_sensor_cam)
    incidence = np.degrees(np.arcsin(abs(seen.normal @ point_cam) / np.linalg.norm(point_cam)))
    assume(0 <= pixel[0, 0] < 640 and 0 <= pixel[0, 1] < 480 and incidence > 5.5)
    found = points_on_plane(pixel, CAMERA, seen, MIN_INCIDENCE_DEG)
    np.testing.assert_allclose(found[0], point_cam, atol=1e-6)


def test_plane_in_camera_is_the_same_plane():
    rotation = Rotation.from_euler("y", 12, degrees=True).as_quat()
    T_sensor_cam = pose_to_matrix([30.0, -4.0, 10.0], rotation)
    plane = LaserPlane(1, np.array([1.0, 0.0, 0.0]), 25.0)
    seen = Plane.of(plane, T_sensor_cam)
    points_cam = np.random.default_rng(1).normal(size=(20, 3)) * 100
    points_cam -= np.outer(points_cam @ seen.normal - seen.offset_mm, seen.normal)
    points_sensor = transform_points(T_sensor_cam, points_cam)
    np.testing.assert_allclose(plane.signed_distance(points_sensor), 0.0, atol=1e-9)


def test_rays_along_the_plane_or_meeting_it_behind_are_refused():
    plane = Plane(np.array([1.0, 0.0, 0.0]), 100.0)
    rays = np.array([[0.6, 0.0, 0.8], [-0.6, 0.0, 0.8], [0.05, 0.0, 1.0]])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    points = intersect_rays(rays, plane, min_incidence_deg=5.0)
    np.testing.assert_allclose(points[0], rays[0] * 100 / 0.6)
    assert np.isnan(points[1]).all(), "the plane is behind this ray"
    assert np.isnan(points[2]).all(), "this ray meets the plane at under 5 degrees"


def test_a_boards_printed_face_is_its_z0_plane_seen_from_the_camera():
    T_cam_board = pose_to_matrix(
        [20.0, -30.0, 600.0], Rotation.from_euler("xy", [25, -10], degrees=True).as_quat()
    )
    face = Plane.z0_of(T_cam_board)
    corners_board = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 80.0, 0.0]])
    corners_cam = transform_points(T_cam_board, corners_board)
    np.testing.assert_allclose(corners_cam @ face.normal, face.offset_mm, atol=1e-9)
