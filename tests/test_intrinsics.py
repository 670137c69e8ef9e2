"""Intrinsic calibration: OpenCV's published left-camera result, and the simulated session."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from stripescan.calibration.camera_info import read_camera_info
from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.intrinsics import calibrate_intrinsics, coverage
from stripescan.calibration.targets import Board, Detection, ViewSet, detect_views, load_board
from stripescan.workflows.calibration_images import images_from_session
from tests.conftest import ROOT, SESSIONS, SHARED_DATA
from tests.helpers.calibration_views import left_views

OPENCV_STEREO = SHARED_DATA / "opencv_stereo"
CALIBRATION_SESSION = SESSIONS / "calibration"
BOARDS = ROOT / "fixtures" / "boards"

needs_shared_data = pytest.mark.skipif(
    not OPENCV_STEREO.is_dir(), reason=f"{OPENCV_STEREO} (real recorded data) is absent"
)


@needs_shared_data
def test_reproduces_opencv_published_left_calibration() -> None:
    result = calibrate_intrinsics(
        left_views(), "left", fix_aspect_ratio=True, outlier_factor=math.inf
    )
    K = result.camera.K
    assert len(result.per_view_px) == 13
    assert result.dropped == ()
    assert result.rms_px == pytest.approx(0.39259, abs=0.01)
    assert K[0, 0] == K[1, 1]
    assert K[0, 0] == pytest.approx(535.9157, abs=0.5)
    assert K[0, 2] == pytest.approx(342.2832, abs=0.5)
    assert K[1, 2] == pytest.approx(235.5708, abs=0.5)
    np.testing.assert_allclose(
        result.camera.dist, [-0.26637, -0.03859, 0.00178, -0.00028, 0.23839], atol=0.01
    )
    # OpenCV's own per-view figures single out left02.jpg (1.18 px against about 0.2 px).
    assert max(result.per_view_px, key=result.per_view_px.get) == "left02.jpg"


@needs_shared_data
def test_outlier_view_is_dropped_and_named() -> None:
    views = left_views()
    result = calibrate_intrinsics(views, "left", fix_aspect_ratio=True)
    assert result.dropped == ("left02.jpg",)
    assert "left02.jpg" not in result.per_view_px
    assert len(result.per_view_px) == 12
    assert result.rms_px < 0.3
    none_allowed = calibrate_intrinsics(
        views, "left", fix_aspect_ratio=True, max_dropped_fraction=0.0
    )
    assert none_allowed.dropped == ()


@pytest.mark.parametrize("camera", ["cam0", "cam1"])
def test_simulated_session_recovers_true_intrinsics(camera: str) -> None:
    truth = read_camera_info(CALIBRATION_SESSION / "calibration" / f"{camera}.yaml")
    board = load_board(BOARDS / "calibration-chessboard.yaml")
    images = list(images_from_session(CALIBRATION_SESSION, camera))
    assert len(images) == 8
    views = detect_views(board, images, chessboard_method="subpix")
    result = calibrate_intrinsics(views, camera)
    K = result.camera.K
    assert result.camera.name == camera
    assert (result.camera.width, result.camera.height) == (truth.width, truth.height)
    assert result.rms_px < 0.1
    np.testing.assert_allclose(np.diag(K)[:2], np.diag(truth.K)[:2], rtol=0.002)
    np.testing.assert_allclose(K[:2, 2], truth.K[:2, 2], atol=1.0)
    assert result.camera.dist[0] == pytest.approx(truth.dist[0], abs=0.01)


def test_view_without_board_is_reported_by_name() -> None:
    board = load_board(BOARDS / "calibration-chessboard.yaml")
    images = list(images_from_session(CALIBRATION_SESSION, "cam0"))
    images.insert(2, ("blank.png", np.full_like(images[0][1], 45)))
    result = calibrate_intrinsics(detect_views(board, images, chessboard_method="subpix"), "cam0")
    assert result.not_found == ("blank.png",)
    assert "blank.png" not in result.per_view_px


def _synthetic_views(camera: CameraModel, board: Board, count: int) -> ViewSet:
    """Exact projections of ``board`` from ``count`` tilted poses."""
    rng = np.random.default_rng(3)
    objects = board.object_points()
    centre = objects.mean(axis=0)
    detections = []
    for k in range(count):
        rotation = cv2.Rodrigues(rng.uniform(-0.5, 0.5, 3))[0]
        points = (objects - centre) @ rotation.T + [0.0, 0.0, rng.uniform(500, 700)]
        pixels = camera.project(points)
        ids = np.arange(board.count)
        detections.append(Detection(f"v{k}", pixels, objects, ids, (camera.width, camera.height)))
    return ViewSet(tuple(detections), ())


def test_exact_projections_give_the_camera_back() -> None:
    camera = CameraModel.from_fov("c", 640, 480, 55.0, dist=[-0.12, 0.05, 0.0, 0.0, 0.0])
    board = Board("chessboard", (9, 6), 25.0)
    result = calibrate_intrinsics(_synthetic_views(camera, board, 10), "c")
    assert result.rms_px < 1e-3
    np.testing.assert_allclose(result.camera.K, camera.K, atol=1e-3)
    # k3 is weakly determined by a 25 mm board at 600 mm; the points pass OpenCV as float32.
    np.testing.assert_allclose(result.camera.dist, camera.dist, atol=1e-3)
    assert result.camera.distortion_model == "plumb_bob"


def test_exact_fisheye_projections_give_the_camera_back() -> None:
    camera = CameraModel.from_fov(
        "f", 640, 480, 100.0, dist=[0.04, -0.01, 0.005, -0.001], distortion_model="equidistant"
    )
    board = Board("chessboard", (9, 6), 25.0)
    views = _synthetic_views(camera, board, 12)
    result = calibrate_intrinsics(
        views, "f", distortion_model="equidistant", outlier_factor=math.inf
    )
    assert result.camera.distortion_model == "equidistant"
    assert len(result.per_view_px) == 12
    assert result.rms_px < 1e-3
    assert max(result.per_view_px.values()) < 1e-3
    np.testing.assert_allclose(result.camera.K, camera.K, atol=1e-2)
    np.testing.assert_allclose(result.camera.dist, camera.dist, atol=1e-3)


def test_rational_model_gives_eight_coefficients() -> None:
    camera = CameraModel.from_fov(
        "r",
        640,
        480,
        60.0,
        dist=[-0.1, 0.02, 0, 0, 0, 0.01, 0, 0],
        distortion_model="rational_polynomial",
    )
    views = _synthetic_views(camera, Board("chessboard", (9, 6), 25.0), 10)
    result = calibrate_intrinsics(views, "r", distortion_model="rational_polynomial")
    assert result.camera.distortion_model == "rational_polynomial"
    assert result.camera.dist.shape == (8,)
    assert result.rms_px < 1e-3


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"distortion_model": "kannala"}, "distortion_model: expected one of"),
        ({"distortion_model": "equidistant", "fix_aspect_ratio": True}, "fix_aspect_ratio"),
        ({"flags": cv2.CALIB_RATIONAL_MODEL}, "CALIB_RATIONAL_MODEL"),
    ],
)
def test_model_options_that_do_not_fit_are_errors(options: dict, message: str) -> None:
    camera = CameraModel.from_fov("c", 640, 480, 55.0)
    views = _synthetic_views(camera, Board("chessboard", (9, 6), 25.0), 4)
    with pytest.raises(ValueError, match=message):
        calibrate_intrinsics(views, "c", **options)


def test_too_few_views_is_an_error() -> None:
    camera = CameraModel.from_fov("c", 640, 480, 55.0)
    views = _synthetic_views(camera, Board("chessboard", (9, 6), 25.0), 2)
    with pytest.raises(ValueError, match="at least 3 views"):
        calibrate_intrinsics(views, "c")


def test_coverage_counts_cells() -> None:
    ids = np.arange(2)
    one_corner = Detection(
        "a", np.array([[5.0, 5.0], [6.0, 6.0]]), np.zeros((2, 3)), ids, (100, 100)
    )
    corners = Detection(
        "b", np.array([[5.0, 5.0], [95.0, 95.0]]), np.zeros((2, 3)), ids, (100, 100)
    )
    assert coverage([one_corner], (100, 100)) == pytest.approx(0.01)
    assert coverage([one_corner, corners], (100, 100)) == pytest.approx(0.02)
