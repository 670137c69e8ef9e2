"""Laser-plane calibration: the robust plane fit, stripe points on the board, and whole
calibrations on the simulated calibration session and on real FabScanPi frames.

The simulated session's helpers (true and detected board poses per view) are shared with
tests/test_handeye.py.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stripescan.calibration.camera import CameraModel
from stripescan.calibration.laser_planes import (
    PlaneView,
    board_extent_mm,
    calibrate_laser_plane,
    fit_plane,
    stripe_points_on_board,
)
from stripescan.calibration.rig_calibration import LaserPlane, RigCalibration, load_rig_calibration
from stripescan.calibration.targets import Board, board_pose, detect
from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.triangulation.stripes import StripeSettings, extract_stripe
from stripescan.utils.transforms import invert, pose_to_matrix
from tests.conftest import SESSIONS
from tests.test_stripes import (
    FABSCAN,
    FABSCAN_PATTERNS,
    FABSCAN_SETTINGS,
    fabscan_image,
    needs_fabscan,
    red_laser_difference,
)

CALIBRATION = SESSIONS / "calibration"
SIM_BOARD = Board("chessboard", (12, 8), 28.0)
FABSCAN_BOARD = Board("chessboard", (10, 8), 7.0)


def angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two plane normals, whichever way each points (deg)."""
    return math.degrees(math.acos(min(1.0, abs(float(u @ v)))))


def plane_error(fitted: LaserPlane, truth: LaserPlane) -> tuple[float, float]:
    """(deg, mm): the normals' angle and the offsets' difference, the fitted normal signed
    like the true one."""
    sign = 1.0 if fitted.normal @ truth.normal >= 0 else -1.0
    return angle_deg(fitted.normal, truth.normal), abs(sign * fitted.offset_mm - truth.offset_mm)


# --- the simulated calibration session ---------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SimView:
    """One sweep and camera of the calibration session: the board's detected and true pose in
    the camera, the flange pose, and the ambient and laser frames (laser id -> image)."""

    name: str
    camera_index: int
    T_world_flange: np.ndarray
    T_cam_board: np.ndarray
    T_cam_board_true: np.ndarray
    ambient: np.ndarray
    lasers: dict[int, np.ndarray]


def calibration_session() -> tuple[RigCalibration, list[SimView]]:
    """The true rig and every (sweep, camera) view in which the board is detected, with the
    board pose from the ambient frame by ``board_pose`` on the true intrinsics."""
    session = SessionReader(CALIBRATION)
    rig = load_rig_calibration(CALIBRATION / "calibration" / "rig.yaml")
    target = load_scene(CALIBRATION / "truth" / "scene.yaml").target
    # The simulator's target frame has its origin at the board's centre; the board frame of
    # calibration.targets at corner 0, the axes alike.
    columns, rows = SIM_BOARD.inner_corners
    centre = [(columns - 1) * SIM_BOARD.square_mm / 2, (rows - 1) * SIM_BOARD.square_mm / 2, 0]
    T_world_board = target.T_world_target @ pose_to_matrix(-np.array(centre), [0, 0, 0, 1])
    views = []
    for sweep, frames in session.sweeps().items():
        for frame in (f for f in frames if f.laser == -1):
            k = rig.camera(frame.camera)
            ambient = session.read_image(frame)
            detection = detect(SIM_BOARD, ambient, f"{sweep}/{frame.camera}")
            assert detection is not None, detection
            T_world_cam = frame.T_world_flange @ rig.T_flange_cam(k)
            views.append(
                SimView(
                    name=detection.name,
                    camera_index=k,
                    T_world_flange=frame.T_world_flange,
                    T_cam_board=board_pose(detection, rig.cameras[k]),
                    T_cam_board_true=invert(T_world_cam) @ T_world_board,
                    ambient=ambient,
                    lasers={
                        f.laser: session.read_image(f)
                        for f in frames
                        if f.camera == frame.camera and f.laser >= 0
                    },
                )
            )
    return rig, views


def stripe_pixels(
    laser: np.ndarray, ambient: np.ndarray | None, settings: StripeSettings | None = None
) -> np.ndarray:
    """The centres (N, 2) px of a laser frame's stripe, found as triangulation finds them."""
    return extract_stripe(laser, ambient, settings=settings or StripeSettings()).pixels()


def plane_views(rig: RigCalibration, views: list[SimView], laser: int, *, true_pose: bool) -> list:
    return [
        PlaneView(
            name=f"{view.name}/laser{laser}",
            camera_index=view.camera_index,
            camera=rig.cameras[view.camera_index],
            T_sensor_cam=rig.T_sensor_cam[view.camera_index],
            T_cam_board=view.T_cam_board_true if true_pose else view.T_cam_board,
            pixels=stripe_pixels(view.lasers[laser], view.ambient),
        )
        for view in views
    ]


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
    """With the true board poses. Measured: 4,786 points on the board, median 0.06 mm from
    their laser's plane and 79 % within 0.5 mm: the rest are where a stripe runs along a
    boundary between columns of squares, whose black and white pull its centre sideways (by
    up to 5 mm here), and RANSAC leaves them out. Unfiltered, the 13,000 more points of the
    stripe on the table 4 mm below, moved onto the board's plane, are 0.8 mm off (median)."""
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
    assert len(unfiltered) > 3 * len(on_board) and np.median(unfiltered) > 0.5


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


def fabscan_camera() -> tuple[CameraModel, LaserPlane]:
    """The scanner's camera and its laser 0 plane (camera frame) from its own configuration.

    Its principal point (625.5, 808.4) is near the centre of the turned 1232 × 1640 image
    (615.5, 819.5), not of the stored 1640 × 1232 one (819.5, 615.5): the matrix is for the
    frames as the scanner processes them, turned, as ``fabscan_image`` returns them.
    """
    config = json.loads((FABSCAN / "reference_dummy.config.json").read_text())["calibration"]
    camera = CameraModel(
        "fabscan", 1232, 1640, np.array(config["camera_matrix"]), config["distortion_vector"]
    )
    plane = config["laser_planes"][0]
    return camera, LaserPlane(0, plane["normal"], plane["distance"])


@pytest.fixture(scope="module")
def fabscan_views():
    return load_fabscan_views()


def load_fabscan_views() -> dict[int, list[PlaneView]]:
    """Per laser, a PlaneView for each FabScanPi pattern frame, with its detected board pose and
    its stripe found with the settings for the scanner's wide red stripes."""
    settings = StripeSettings(**FABSCAN_SETTINGS)
    camera, _ = fabscan_camera()
    views: dict[int, list[PlaneView]] = {0: [], 1: []}
    for number in FABSCAN_PATTERNS:
        detection = detect(FABSCAN_BOARD, fabscan_image(number), f"{number:03d}")
        assert detection is not None, number
        T_cam_board = board_pose(detection, camera)
        for laser in (0, 1):
            views[laser].append(
                PlaneView(
                    name=f"{number + 1 + laser:03d}",
                    camera_index=0,
                    camera=camera,
                    T_sensor_cam=np.eye(4),  # the scanner's planes are in its camera's frame
                    T_cam_board=T_cam_board,
                    pixels=stripe_pixels(
                        red_laser_difference(fabscan_image(number + 1 + laser)), None, settings
                    ),
                )
            )
    return views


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
