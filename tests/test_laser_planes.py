"""Laser-plane calibration: the robust plane fit, stripe points on the board, and whole
calibrations on the simulated calibration session and on real FabScanPi frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.laser_planes import (
    board_extent_mm,
    calibrate_laser_plane,
    fit_plane,
    stripe_points_on_board,
)
from stripescan.calibration.rig_calibration import LaserPlane
from stripescan.utils.transforms import invert, pose_to_matrix
from tests.helpers.calibration_views import (
    SIM_BOARD,
    angle_deg,
    calibration_session,
    plane_error,
    plane_views,
    stripe_pixels,
)
from tests.helpers.fabscan import (
    FABSCAN_BOARD,
    fabscan_camera,
    load_fabscan_views,
    needs_fabscan,
)


@pytest.fixture(scope="module")
def session():
    return calibration_session()


def test_every_view_shows_the_board_and_its_detected_pose_is_close(session):
    rig, views = session
    assert len(views) == 16
    for view in views:
        n, n_true = view.T_cam_board[:3, 2], view.T_cam_board_true[:3, 2]
        assert angle_deg(n, n_true) < 0.1, view.name  # measured 0.056° at most
        # a half-turned detection would reverse x: the views must agree on the board's frame
        assert view.T_cam_board[:3, 0] @ view.T_cam_board_true[:3, 0] > 0.999, view.name


def test_stripe_points_lie_on_the_laser_plane_and_on_the_board(session):
    """With the true board poses. Measured: 7,729 points on the board, median 0.02 mm from
    their laser's plane and 86 % within 0.5 mm: the rest are where a stripe runs along a
    boundary between columns of squares, whose black and white pull its centre sideways (by
    up to 5 mm here), and RANSAC leaves them out. Unfiltered, the 15,300 more points of the
    stripe on the table 4 mm below, moved onto the board's plane, are 0.6 mm off (median)."""
    rig, views = session
    x_min, x_max, y_min, y_max = board_extent_mm(SIM_BOARD)
    on_board, unfiltered = [], []
    for view in views:
        k = view.camera_index
        T_board_cam = invert(view.T_cam_board_true)
        for laser in rig.lasers:
            pixels = stripe_pixels(view.lasers[laser.id], view.ambient)
            args = (pixels, rig.cameras[k], view.T_cam_board_true)
            points = stripe_points_on_board(*args, board=SIM_BOARD)
            local = points @ T_board_cam[:3, :3].T + T_board_cam[:3, 3]
            assert np.all((local[:, 0] >= x_min) & (local[:, 0] <= x_max)), view.name
            assert np.all((local[:, 1] >= y_min) & (local[:, 1] <= y_max)), view.name
            assert np.allclose(local[:, 2], 0.0, atol=1e-9)
            T = rig.T_sensor_cam[k]
            on_board.append(laser.signed_distance(points @ T[:3, :3].T + T[:3, 3]))
            everything = stripe_points_on_board(*args)
            unfiltered.append(laser.signed_distance(everything @ T[:3, :3].T + T[:3, 3]))
    on_board, unfiltered = np.abs(np.concatenate(on_board)), np.abs(np.concatenate(unfiltered))
    assert len(on_board) > 4000
    assert np.median(on_board) < 0.1 and np.mean(on_board < 0.5) > 0.75
    assert len(unfiltered) - len(on_board) > 10_000 and np.median(unfiltered) > 0.5


@pytest.mark.parametrize("true_pose", [True, False], ids=["true board pose", "detected pose"])
def test_planes_of_the_simulated_session_are_within_the_requirement(session, true_pose):
    """Requirement: normal within 0.05°, offset within 0.1 mm. Measured with the detected board
    poses: 0.002°/0.008 mm, 0.006°/0.040 mm, 0.005°/0.004 mm for lasers 0, 1, 2 (with the true
    poses 0.002°/0.015 mm, 0.005°/0.005 mm, 0.009°/0.079 mm); residual 0.07-0.09 mm, 72-79 %
    inliers; the two cameras' planes within 0.05° and 0.04 mm of each other."""
    rig, views = session
    for truth in rig.lasers:
        result = calibrate_laser_plane(
            truth.id, plane_views(rig, views, truth.id, true_pose=true_pose), board=SIM_BOARD
        )
        degrees, mm = plane_error(result.plane, truth)
        assert result.plane.id == truth.id
        assert degrees < 0.05 and mm < 0.1, (truth.id, degrees, mm)
        assert result.residual_mm < 0.2
        assert result.inliers > 0.6 * result.points > 500
        # the board lies flat while the sensor tilts round it by up to ~32° either way
        assert result.board_angle_spread_deg > 30.0
        assert result.camera_disagreement_deg < 0.1
        assert result.camera_disagreement_mm < 0.1
        # laser 0 misses the board in sweep 7, laser 2 (nearly) in sweep 3
        assert 13 <= len(result.views) <= 16
        assert result.plane.offset_mm >= 0.0


def test_one_board_pose_does_not_determine_the_plane(session):
    """Both cameras of one sweep see the board in one plane of the sensor frame: every stripe
    point lies on one line, which any plane through it fits."""
    rig, views = session
    one_sweep = [view for view in views if view.name.startswith("0/")]
    with pytest.raises(ValueError, match="span"):
        calibrate_laser_plane(0, plane_views(rig, one_sweep, 0, true_pose=False), board=SIM_BOARD)


# --- the robust fit ----------------------------------------------------------------------------


def random_plane(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    normal = rng.normal(size=3)
    return normal / np.linalg.norm(normal), float(rng.uniform(-200, 200))


def points_on(normal: np.ndarray, offset: float, count: int, rng: np.random.Generator):
    """``count`` points of the plane within 100 mm of its foot point, mm."""
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    a, b = rng.uniform(-100, 100, size=(2, count))
    return offset * normal + a[:, None] * u + b[:, None] * v


@given(seed=st.integers(0, 2**32 - 1), outlier_fraction=st.floats(0.0, 0.5))
def test_fit_plane_finds_the_plane_among_outliers(seed, outlier_fraction):
    rng = np.random.default_rng(seed)
    normal, offset = random_plane(rng)
    on = points_on(normal, offset, 400, rng) + rng.normal(0.0, 0.05, size=(400, 3))
    count = int(outlier_fraction * 400)
    # outliers at least 2 mm off the plane, on either side
    off = points_on(normal, offset, count, rng)
    off += normal * (rng.choice([-1.0, 1.0], count) * rng.uniform(2.0, 50.0, count))[:, None]
    points = np.concatenate([on, off])
    fitted_normal, fitted_offset, inliers = fit_plane(points, threshold_mm=0.5)
    sign = 1.0 if fitted_normal @ normal >= 0 else -1.0
    assert angle_deg(fitted_normal, normal) < 0.05
    assert abs(sign * fitted_offset - offset) < 0.02
    assert fitted_offset >= 0.0
    assert abs(np.linalg.norm(fitted_normal) - 1.0) < 1e-12
    assert not inliers[400:].any()
    assert inliers[:400].mean() > 0.99


def test_fit_plane_is_seeded():
    rng = np.random.default_rng(3)
    points = points_on(*random_plane(rng), 300, rng) + rng.normal(0, 1.0, size=(300, 3))
    first, again = fit_plane(points, seed=7), fit_plane(points, seed=7)
    assert np.array_equal(first[0], again[0]) and first[1] == again[1]
    assert np.array_equal(first[2], again[2])


def test_fit_plane_refuses_what_spans_no_plane():
    with pytest.raises(ValueError, match="at least 3"):
        fit_plane(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        fit_plane(np.zeros((5, 2)))
    line = np.outer(np.arange(10.0), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="collinear"):
        fit_plane(line)


def test_no_stripe_gives_no_points():
    camera = CameraModel.from_fov("cam", 64, 48, 60.0)
    dark = np.zeros((48, 64), np.uint8)
    T_cam_board = pose_to_matrix([0, 0, 500], [0, 0, 0, 1])
    assert stripe_points_on_board(stripe_pixels(dark, dark), camera, T_cam_board).shape == (0, 3)


# --- real FabScanPi frames ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def fabscan_views():
    return load_fabscan_views()


@needs_fabscan
def test_fabscan_planes_agree_with_the_scanners_calibration(fabscan_views):
    """Requirement: laser 0 within 1° and 1.5 mm of the scanner's own plane. Measured: normal
    (0.7951, -0.0228, 0.6060), 76.59 mm: 0.67° and 0.89 mm off; residual 0.08 mm; 13 views
    (in 068, 071, 074 and 077 the stripe misses the board). Laser 1, which the configuration
    has no plane for: (-0.8476, -0.0196, 0.5303), 75.53 mm, residual 0.10 mm, 16 views, 0.8°
    and 1.1 mm from SOURCE.txt's own computation. Board normals span 43° and 53°."""
    _, reference = fabscan_camera()
    laser0 = calibrate_laser_plane(0, fabscan_views[0], board=FABSCAN_BOARD)
    degrees, mm = plane_error(laser0.plane, reference)
    assert degrees < 1.0 and mm < 1.5, (degrees, mm)
    assert laser0.residual_mm < 0.2
    assert laser0.camera_disagreement_deg is None  # one camera
    assert "068" not in laser0.views
    laser1 = calibrate_laser_plane(1, fabscan_views[1], board=FABSCAN_BOARD)
    assert laser1.residual_mm < 0.2
    # SOURCE.txt's own computation from these frames (its compute_reference.py)
    normal = np.array([-0.840, -0.022, 0.542])
    source = LaserPlane(1, normal / np.linalg.norm(normal), 76.64)
    degrees, mm = plane_error(laser1.plane, source)
    assert degrees < 1.0 and mm < 1.5, (laser1.plane.normal, laser1.plane.offset_mm)
