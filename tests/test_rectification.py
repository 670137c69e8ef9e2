"""Stereo rectification: rows that are epipolar lines, the baseline in P, OpenCV's own mapping,
and the rectified camera_info files a ROS stereo pipeline reads."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from stripescan.calibration.camera_info import read_camera_info, read_rectification
from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.rectification import Rectification, stereo_rectification
from stripescan.calibration.rig_calibration import RigCalibration, save_rig_calibration
from stripescan.utils.transforms import invert
from stripescan.utils.validation import FieldError

PLUMB_BOB = CameraModel.from_fov("left", 640, 480, 60.0, dist=[-0.08, 0.02, 0.001, -0.0005, 0.0])
FISHEYE = CameraModel.from_fov(
    "left", 640, 480, 100.0, dist=[0.04, -0.01, 0.005, -0.001], distortion_model="equidistant"
)


def _pair(camera: CameraModel) -> tuple[CameraModel, CameraModel, np.ndarray]:
    """``camera`` and a slightly different second one 120 mm to its right, toed in 4°."""
    other = CameraModel(
        "right",
        camera.width,
        camera.height,
        camera.K * [[1.01, 1, 1], [1, 1.01, 1], [1, 1, 1]] + [[0, 0, 3], [0, 0, -2], [0, 0, 0]],
        camera.dist * 0.9,
        camera.distortion_model,
    )
    T_cam0_cam1 = np.eye(4)
    T_cam0_cam1[:3, :3] = cv2.Rodrigues(np.array([0.01, -np.radians(4.0), 0.005]))[0]
    T_cam0_cam1[:3, 3] = [120.0, 2.0, -3.0]
    return camera, other, T_cam0_cam1


def _seen_by_both(camera0, camera1, T_cam0_cam1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (cam0 frame, mm) 400-1500 mm ahead in both images, and their distorted pixels."""
    rng = np.random.default_rng(2)
    depth = rng.uniform(400.0, 1500.0, 400)
    points = np.column_stack((rng.uniform(-0.3, 0.3, (400, 2)) * depth[:, None], depth))
    in1 = points @ invert(T_cam0_cam1)[:3, :3].T + invert(T_cam0_cam1)[:3, 3]
    return points, camera0.project(points), camera1.project(in1)


@pytest.mark.parametrize("camera", [PLUMB_BOB, FISHEYE], ids=["plumb_bob", "equidistant"])
def test_rows_are_epipolar_lines_and_disparity_gives_depth(camera: CameraModel) -> None:
    camera0, camera1, T_cam0_cam1 = _pair(camera)
    rect0, rect1 = stereo_rectification(camera0, camera1, T_cam0_cam1)
    points, pixels0, pixels1 = _seen_by_both(camera0, camera1, T_cam0_cam1)
    r0, r1 = rect0.pixels(camera0, pixels0), rect1.pixels(camera1, pixels1)
    assert np.all(np.isfinite(r0)) and np.all(np.isfinite(r1))
    np.testing.assert_allclose(r0[:, 1], r1[:, 1], atol=1e-6)
    baseline = np.linalg.norm(T_cam0_cam1[:3, 3])
    assert rect1.baseline_mm == pytest.approx(baseline, rel=1e-9)
    assert rect0.baseline_mm == 0.0
    # Depth in the rectified frame from disparity, as stereo_image_proc computes it.
    depth = (points @ rect0.R.T)[:, 2]
    np.testing.assert_allclose(r0[:, 0] - r1[:, 0], rect1.P[0, 0] * baseline / depth, rtol=1e-6)


@pytest.mark.parametrize("camera", [PLUMB_BOB, FISHEYE], ids=["plumb_bob", "equidistant"])
def test_rectified_pixels_are_opencvs(camera: CameraModel) -> None:
    camera0, camera1, T_cam0_cam1 = _pair(camera)
    _, rect1 = stereo_rectification(camera0, camera1, T_cam0_cam1)
    _, _, pixels1 = _seen_by_both(camera0, camera1, T_cam0_cam1)
    undistort = cv2.fisheye.undistortPoints if camera.distortion_model == "equidistant" else (
        cv2.undistortPoints
    )  # fmt: skip
    expected = undistort(
        pixels1.reshape(-1, 1, 2), camera1.K, camera1.dist, R=rect1.R, P=rect1.P
    ).reshape(-1, 2)
    ours = rect1.pixels(camera1, pixels1)
    assert np.all(np.isfinite(ours))
    np.testing.assert_allclose(ours, expected, atol=1e-6)


def test_pairs_without_rectified_images() -> None:
    camera0, camera1, T_cam0_cam1 = _pair(PLUMB_BOB)
    ahead = np.eye(4)
    ahead[:3, 3] = [10.0, 0.0, 100.0]
    assert stereo_rectification(camera0, camera1, np.eye(4)) is None
    assert stereo_rectification(camera0, camera1, ahead) is None
    fisheye1 = CameraModel(
        "right", 640, 480, FISHEYE.K, FISHEYE.dist, distortion_model="equidistant"
    )
    with pytest.raises(ValueError, match="both equidistant or neither"):
        stereo_rectification(camera0, fisheye1, T_cam0_cam1)


@pytest.mark.parametrize(
    ("R", "P", "field"),
    [
        (np.diag([1.0, 1.0, -1.0]), np.hstack([PLUMB_BOB.K, np.zeros((3, 1))]), "R"),
        (np.eye(3) * 1.01, np.hstack([PLUMB_BOB.K, np.zeros((3, 1))]), "R"),
        (np.eye(3), PLUMB_BOB.K, "P"),
        (np.eye(3), np.hstack([PLUMB_BOB.K * [[-1], [1], [1]], np.zeros((3, 1))]), "P"),
        (np.eye(3), np.hstack([PLUMB_BOB.K, [[0.0], [0.0], [1.0]]]), "P"),
    ],
)
def test_a_bad_rectification_names_its_field(R, P, field) -> None:
    with pytest.raises(FieldError, match=f"^{field}: expected"):
        Rectification(R, P)


@pytest.mark.parametrize("camera", [PLUMB_BOB, FISHEYE], ids=["plumb_bob", "equidistant"])
def test_rig_files_carry_the_rectification_in_ros_units(tmp_path, camera: CameraModel) -> None:
    camera0, camera1, T_cam0_cam1 = _pair(camera)
    rig = RigCalibration(
        "pair",
        (CameraModel("cam0", 640, 480, camera0.K, camera0.dist, camera.distortion_model),
         CameraModel("cam1", 640, 480, camera1.K, camera1.dist, camera.distortion_model)),
        (np.eye(4), T_cam0_cam1),
        (),
        np.eye(4),
    )  # fmt: skip
    save_rig_calibration(rig, tmp_path / "rig.yaml")
    expected = stereo_rectification(*rig.cameras, T_cam0_cam1)
    for k, name in enumerate(("cam0", "cam1")):
        path = tmp_path / f"{name}.yaml"
        read = read_rectification(path)
        np.testing.assert_array_equal(read.R, expected[k].R)
        np.testing.assert_allclose(read.P, expected[k].P, rtol=1e-15, atol=0.0)
        assert read_camera_info(path).distortion_model == camera.distortion_model
    # ROS keeps P's translation in metres: Tx = -fx' * B with B in m.
    written = yaml.safe_load((tmp_path / "cam1.yaml").read_text())
    P = np.reshape(written["projection_matrix"]["data"], (3, 4))
    assert P[0, 3] == pytest.approx(-P[0, 0] * np.linalg.norm(T_cam0_cam1[:3, 3]) / 1000.0)


def test_a_lone_camera_file_is_unrectified(tmp_path) -> None:
    rig = RigCalibration("one", (PLUMB_BOB,), (np.eye(4),), (), np.eye(4))
    save_rig_calibration(rig, tmp_path / "rig.yaml")
    read = read_rectification(tmp_path / "left.yaml")
    np.testing.assert_array_equal(read.R, np.eye(3))
    np.testing.assert_array_equal(read.P, np.hstack([PLUMB_BOB.K, np.zeros((3, 1))]))
