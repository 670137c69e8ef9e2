"""Stereo extrinsics: the simulated rig's true T_cam0_cam1, OpenCV's real stereo pairs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.intrinsics import calibrate_intrinsics
from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.calibration.stereo import calibrate_stereo
from stripescan.calibration.targets import Board, Detection, ViewSet, detect_views, load_board
from stripescan.utils.transforms import invert
from stripescan.workflows.calibration_images import (
    images_from_session,
    pairs_from_session,
)
from tests.conftest import ROOT, SESSIONS, SHARED_DATA
from tests.helpers.calibration_views import opencv_stereo

OPENCV_STEREO = SHARED_DATA / "opencv_stereo"
CALIBRATION_SESSION = SESSIONS / "calibration"
BOARDS = ROOT / "fixtures" / "boards"


def _rotation_deg(T: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(T[:3, :3])[0])))


def _kept(views: ViewSet, names) -> ViewSet:
    """The views an intrinsic calibration kept (its outliers left out)."""
    return ViewSet(tuple(d for d in views.detections if d.name in names), views.not_found)


def test_simulated_session_recovers_true_extrinsics() -> None:
    rig = load_rig_calibration(CALIBRATION_SESSION / "calibration" / "rig.yaml")
    board = load_board(BOARDS / "calibration-chessboard.yaml")
    views, cameras = [], []
    for name in ("cam0", "cam1"):
        found = detect_views(
            board, images_from_session(CALIBRATION_SESSION, name), chessboard_method="subpix"
        )
        intrinsics = calibrate_intrinsics(found, name)
        views.append(_kept(found, intrinsics.per_view_px))
        cameras.append(intrinsics.camera)
    result = calibrate_stereo(*views, *cameras, pair_names=pairs_from_session(CALIBRATION_SESSION))
    T_true = invert(rig.T_sensor_cam[0]) @ rig.T_sensor_cam[1]
    error = invert(T_true) @ result.T_cam0_cam1
    assert len(result.views) >= 7
    assert result.rms_px < 0.1
    assert result.epipolar_px < 0.1
    assert _rotation_deg(error) < 0.1
    assert np.linalg.norm(result.T_cam0_cam1[:3, 3] - T_true[:3, 3]) < 1.0


PLUMB_BOB = CameraModel.from_fov("c", 640, 480, 60.0, dist=[-0.05, 0.01, 0.0, 0.0, 0.0])
FISHEYE = CameraModel.from_fov(
    "c", 640, 480, 90.0, dist=[0.03, -0.01, 0.004, -0.001], distortion_model="equidistant"
)


def _synthetic_pair(
    half_turn_cam1: set[int], camera: CameraModel = PLUMB_BOB
) -> tuple[ViewSet, ViewSet, CameraModel, np.ndarray]:
    """Exact projections into two ``camera``s about 200 mm apart; cam1's corners of the views
    in ``half_turn_cam1`` are labelled from the grid's other end, as a detector may do."""
    T_cam0_cam1 = np.eye(4)
    T_cam0_cam1[:3, :3] = cv2.Rodrigues(np.array([0.0, -0.2, 0.0]))[0]
    T_cam0_cam1[:3, 3] = [200.0, 0.0, 20.0]
    board = Board("chessboard", (9, 6), 25.0)
    objects = board.object_points()
    rng = np.random.default_rng(5)
    views0, views1 = [], []
    for k in range(6):
        T_cam0_board = np.eye(4)
        T_cam0_board[:3, :3] = cv2.Rodrigues(rng.uniform(-0.4, 0.4, 3))[0]
        T_cam0_board[:3, 3] = [0.0, -60.0, 700.0]
        T_cam0_board[:3, 3] -= T_cam0_board[:3, :3] @ objects.mean(axis=0) - [100.0, 0.0, 0.0]
        in0 = objects @ T_cam0_board[:3, :3].T + T_cam0_board[:3, 3]
        in1 = in0 @ invert(T_cam0_cam1)[:3, :3].T + invert(T_cam0_cam1)[:3, 3]
        pixels1 = camera.project(in1)
        if k in half_turn_cam1:
            pixels1 = pixels1[::-1]
        ids = np.arange(board.count)
        views0.append(Detection(f"v{k}", camera.project(in0), objects, ids, (640, 480)))
        views1.append(Detection(f"v{k}", pixels1, objects, ids, (640, 480)))
    return ViewSet(tuple(views0), ()), ViewSet(tuple(views1), ()), camera, T_cam0_cam1


@pytest.mark.parametrize("half_turned", [set(), {1, 4}])
@pytest.mark.parametrize("lens", [PLUMB_BOB, FISHEYE], ids=["plumb_bob", "equidistant"])
def test_half_turned_labels_are_settled(half_turned: set[int], lens: CameraModel) -> None:
    views0, views1, camera, T_true = _synthetic_pair(half_turned, lens)
    result = calibrate_stereo(views0, views1, camera, camera)
    assert result.views == tuple(f"v{k}" for k in range(6))
    assert result.rms_px < 1e-3
    assert result.epipolar_px < 1e-3
    assert result.rectified_row_px < 1e-3
    assert result.baseline_mm == pytest.approx(np.linalg.norm(T_true[:3, 3]), abs=1e-3)
    np.testing.assert_allclose(result.T_cam0_cam1, T_true, atol=1e-3)


def test_pairs_by_callable_and_no_pairs_is_an_error() -> None:
    views0, views1, camera, T_true = _synthetic_pair(set())
    renamed = ViewSet(
        tuple(
            Detection(f"r{d.name}", d.image_points, d.object_points, d.ids, d.image_size)
            for d in views1.detections
        ),
        (),
    )
    result = calibrate_stereo(views0, renamed, camera, camera, pair_names=lambda n: f"r{n}")
    np.testing.assert_allclose(result.T_cam0_cam1, T_true, atol=1e-3)
    with pytest.raises(ValueError, match="no view pairs"):
        calibrate_stereo(views0, renamed, camera, camera)


@pytest.mark.skipif(not OPENCV_STEREO.is_dir(), reason=f"{OPENCV_STEREO} is absent")
def test_opencv_stereo_pairs_calibrate() -> None:
    result = opencv_stereo()
    assert len(result.views) >= 12
    assert result.rms_px < 1.0
    assert result.epipolar_px < 0.5
    # Measured 0.119 px: ROS camera_calibration's epipolar figure of a good pair.
    assert result.rectified_row_px < 0.25
    # The cameras sit side by side: the baseline is mostly along x.
    baseline = result.T_cam0_cam1[:3, 3]
    assert abs(baseline[0]) > 5 * np.linalg.norm(baseline[1:])
