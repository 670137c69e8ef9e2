"""Hand–eye calibration: synthetic views of a board at known robot poses (exact, noisy, with an
outlier, eye-in-hand and eye-to-hand, two cameras pooled), the simulated calibration session
against its true T_flange_sensor, and a real robot's ChArUco set against its reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.handeye import METHODS, HandEyeView, calibrate_handeye
from stripescan.calibration.targets import Board, Detection, load_board
from stripescan.utils.transforms import invert, is_rigid, pose_to_matrix
from tests.conftest import ROOT
from tests.helpers.calibration_views import calibration_session
from tests.helpers.charuco_handeye import (
    BASE_TO_CAMERA_MM,
    OUTLIER_VIEW,
    charuco_board,
    charuco_views,
    needs_charuco,
)

BOARD = Board("chessboard", (9, 6), 30.0)
CAMERA = CameraModel.from_fov("cam0", 1280, 960, 60.0, dist=[-0.05, 0.01, 0.0, 0.0, 0.0])


def transform_error(T: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(deg, mm): the rotation angle and translation distance between two 4x4 transforms."""
    E = invert(truth) @ T
    return math.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()), float(
        np.linalg.norm(T[:3, 3] - truth[:3, 3])
    )


def random_transform(rng: np.random.Generator, angle_deg: float, reach_mm: float) -> np.ndarray:
    rotation = Rotation.from_rotvec(rng.normal(size=3) * math.radians(angle_deg) / math.sqrt(3))
    return pose_to_matrix(rng.uniform(-reach_mm, reach_mm, 3), rotation.as_quat())


def seen(name: str, T_cam_board: np.ndarray, rng, noise_px: float) -> Detection:
    corners = BOARD.object_points() @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    pixels = CAMERA.project(corners) + rng.normal(0.0, noise_px, (BOARD.count, 2))
    return Detection(name, pixels, BOARD.object_points(), np.arange(BOARD.count), (1280, 960))


def synthetic_views(
    rng, count: int, T_mount_sensor, T_sensor_cam, *, mount="eye_in_hand", noise_px=0.0
) -> list[HandEyeView]:
    """Board views at ~500 mm, tilted ±25°: eye-in-hand, the board still in the base and the
    flange moving round it; eye-to-hand, the sensor still and the board on the moving flange."""
    T_holder_board = pose_to_matrix([600.0, 100.0, 0.0], [0, 0, 0, 1])
    views = []
    for k in range(count):
        look = random_transform(rng, 25.0, 60.0) @ pose_to_matrix([-120, -75, 500], [1, 0, 0, 0])
        T_board_cam = look  # the camera's pose as the board sees it
        if mount == "eye_in_hand":
            T_base_cam = T_holder_board @ T_board_cam
            T_base_flange = T_base_cam @ invert(T_mount_sensor @ T_sensor_cam)
        else:
            T_base_cam = T_mount_sensor @ T_sensor_cam
            T_base_flange = T_base_cam @ invert(T_board_cam) @ invert(T_holder_board)
        detection = seen(str(k), invert(T_board_cam), rng, noise_px)
        views.append(HandEyeView(str(k), T_base_flange, detection, CAMERA, T_sensor_cam))
    return views


@pytest.fixture()
def rig_truth():
    rng = np.random.default_rng(5)
    return random_transform(rng, 20.0, 100.0), random_transform(rng, 10.0, 120.0)


@pytest.mark.parametrize("mount", ["eye_in_hand", "eye_to_hand"])
def test_exact_views_give_the_hand_eye_from_every_start(rig_truth, mount):
    T_mount_sensor, T_sensor_cam = rig_truth
    views = synthetic_views(np.random.default_rng(1), 10, T_mount_sensor, T_sensor_cam, mount=mount)
    result = calibrate_handeye(views, mount=mount)
    assert set(result.per_method) == set(METHODS) and result.start in METHODS
    degrees, mm = transform_error(result.T_mount_sensor, T_mount_sensor)
    assert degrees < 1e-6 and mm < 1e-5 and is_rigid(result.T_mount_sensor)
    assert result.rms_px < 1e-6 and result.mean_pose_error_mm < 1e-5
    assert all(after < 1e-6 for _, after in result.per_method.values())
    assert result.dropped == () and result.mount == mount


@pytest.mark.parametrize("mount", ["eye_in_hand", "eye_to_hand"])
def test_pixel_noise_is_averaged_over_every_corner(rig_truth, mount):
    """0.3 px of corner noise over 12 views: the refinement reads every corner, and lands far
    closer to the truth than the spread of the views' own poses. Measured 0.005° and 0.02 mm
    both ways, RMS 0.42 px (0.3 px in u and in v)."""
    T_mount_sensor, T_sensor_cam = rig_truth
    views = synthetic_views(
        np.random.default_rng(2), 12, T_mount_sensor, T_sensor_cam, mount=mount, noise_px=0.3
    )
    result = calibrate_handeye(views, mount=mount)
    degrees, mm = transform_error(result.T_mount_sensor, T_mount_sensor)
    assert degrees < 0.02 and mm < 0.2, (degrees, mm)
    assert result.rms_px == pytest.approx(0.3 * math.sqrt(2), rel=0.1)  # u and v
    # every closed-form start refines to the same answer
    refined = [after for _, after in result.per_method.values()]
    assert max(refined) - min(refined) < 1e-6


def test_an_outlier_view_is_dropped_and_named(rig_truth):
    T_mount_sensor, T_sensor_cam = rig_truth
    rng = np.random.default_rng(3)
    views = synthetic_views(rng, 10, T_mount_sensor, T_sensor_cam, noise_px=0.3)
    # the robot reported the wrong pose for view 4: 20 mm off
    bad = views[4]
    moved = pose_to_matrix([20.0, 0.0, 0.0], [0, 0, 0, 1]) @ bad.T_base_flange
    views[4] = HandEyeView(bad.name, moved, bad.detection, bad.camera, bad.T_sensor_cam)
    result = calibrate_handeye(views)
    assert result.dropped == ("4",) and "4" not in result.pose_error
    assert result.per_view_px["4"] > 10 * result.rms_px
    degrees, mm = transform_error(result.T_mount_sensor, T_mount_sensor)
    assert degrees < 0.02 and mm < 0.2


def test_two_cameras_are_pooled_through_their_sensor_poses(rig_truth):
    T_mount_sensor, T_sensor_cam0 = rig_truth
    T_sensor_cam1 = T_sensor_cam0 @ pose_to_matrix([240.0, 0, 0], [0, 0.05, 0, 0.99875])
    rng = np.random.default_rng(4)
    both = [
        *synthetic_views(rng, 5, T_mount_sensor, T_sensor_cam0, noise_px=0.2),
        *[
            HandEyeView(f"b{v.name}", v.T_base_flange, v.detection, v.camera, v.T_sensor_cam)
            for v in synthetic_views(rng, 5, T_mount_sensor, T_sensor_cam1, noise_px=0.2)
        ],
    ]
    result = calibrate_handeye(both)
    degrees, mm = transform_error(result.T_mount_sensor, T_mount_sensor)
    assert degrees < 0.03 and mm < 0.3


def test_bad_inputs_are_refused(rig_truth):
    T_mount_sensor, T_sensor_cam = rig_truth
    views = synthetic_views(np.random.default_rng(6), 5, T_mount_sensor, T_sensor_cam)
    with pytest.raises(ValueError, match="at least 3"):
        calibrate_handeye(views[:2])
    with pytest.raises(ValueError, match="distinct view names"):
        calibrate_handeye([views[0], *views])
    with pytest.raises(ValueError, match="mount"):
        calibrate_handeye(views, mount="on_the_ceiling")


# --- the simulated calibration session ---------------------------------------------------------


@pytest.fixture(scope="module")
def session():
    return calibration_session()


@pytest.mark.parametrize("cameras", [(0,), (1,), (0, 1)], ids=["cam0", "cam1", "both"])
def test_hand_eye_of_the_simulated_session_is_within_the_requirement(session, cameras):
    """Requirement: rotation within 0.1°, translation within 0.5 mm. Measured: cam0 0.019° and
    0.11 mm, cam1 0.023° and 0.06 mm, both cameras 0.010° and 0.07 mm (the closed-form starts
    before gave 0.011° and 0.28 mm); reprojection RMS 0.11 px. Eight views, tilted by up to
    ~30° round a board lying flat; both cameras' views of one sweep are pooled by their
    T_sensor_cam."""
    rig, views = session
    used = [
        HandEyeView(
            view.name,
            view.T_world_flange,
            view.detection,
            rig.cameras[view.camera_index],
            rig.T_sensor_cam[view.camera_index],
        )
        for view in views
        if view.camera_index in cameras
    ]
    result = calibrate_handeye(used)
    degrees, mm = transform_error(result.T_mount_sensor, rig.T_flange_sensor)
    assert degrees < 0.1 and mm < 0.5, (result.start, degrees, mm)
    assert result.rms_px < 0.2 and result.dropped == ()


# --- a real robot ------------------------------------------------------------------------------


@needs_charuco
def test_a_real_robots_charuco_set_meets_its_librarys_own_test():
    """ROS-Industrial's test of this eye-to-hand set: sqrt(cost per observation) < 1.5 px (as
    Ceres counts it: half the sum of squared residuals over their number, u and v apart), and
    the camera → target pose predicted for each view within 6 mm and 1.5° of its PnP pose on
    average. Measured: corner RMS 2.51 px, so sqrt(cost per observation) 1.25 px; 5.1 mm and
    0.88° on average; view 15 dropped (its corners 7.8 px off); base -> camera (-18.7, 1268.7,
    285.6) mm, the data set's reference about (-19, 1269, 286)."""
    assert (
        load_board(ROOT / "fixtures" / "boards" / "ros-industrial-charuco.yaml") == charuco_board()
    )
    result = calibrate_handeye(charuco_views(), mount="eye_to_hand")
    assert result.rms_px / 2.0 < 1.5
    assert result.mean_pose_error_mm < 6.0 and result.mean_pose_error_deg < 1.5
    assert result.dropped == (OUTLIER_VIEW,)
    np.testing.assert_allclose(result.T_mount_sensor[:3, 3], BASE_TO_CAMERA_MM, atol=10.0)
