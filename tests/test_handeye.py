"""Hand–eye calibration: exact and noisy synthetic poses, and the simulated calibration
session's detected board poses against the true T_flange_sensor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stripescan.calibration.handeye import METHODS, calibrate_handeye, target_spread
from stripescan.utils.transforms import invert, is_rigid, pose_to_matrix
from tests.helpers.calibration_views import calibration_session


def transform_error(T: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(deg, mm): the rotation angle and translation distance between two 4x4 transforms."""
    E = invert(truth) @ T
    return math.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()), float(
        np.linalg.norm(T[:3, 3] - truth[:3, 3])
    )


def random_transform(rng: np.random.Generator, angle_deg: float, reach_mm: float) -> np.ndarray:
    rotation = Rotation.from_rotvec(rng.normal(size=3) * math.radians(angle_deg) / math.sqrt(3))
    return pose_to_matrix(rng.uniform(-reach_mm, reach_mm, 3), rotation.as_quat())


def synthetic_views(rng: np.random.Generator, count: int, T_flange_sensor, T_sensor_cam):
    """Flange poses round a fixed target (±25° of tilt), and the target seen from the camera."""
    T_base_target = pose_to_matrix([600.0, 100.0, 0.0], [0, 0, 0, 1])
    T_base_flange, T_cam_target = [], []
    for _ in range(count):
        # the sensor looks down at the target from ~500 mm, tilted about random axes
        look = random_transform(rng, 25.0, 80.0) @ pose_to_matrix([0, 0, 500], [1, 0, 0, 0])
        T_base_cam = T_base_target @ look
        T_base_flange.append(T_base_cam @ invert(T_flange_sensor @ T_sensor_cam))
        T_cam_target.append(invert(T_base_cam) @ T_base_target)
    return T_base_flange, T_cam_target


@pytest.fixture()
def rig_truth():
    rng = np.random.default_rng(5)
    return random_transform(rng, 20.0, 100.0), random_transform(rng, 10.0, 120.0)


def test_exact_poses_give_the_hand_eye_by_every_method(rig_truth):
    T_flange_sensor, T_sensor_cam = rig_truth
    flange, target = synthetic_views(np.random.default_rng(1), 10, T_flange_sensor, T_sensor_cam)
    result = calibrate_handeye(flange, target, T_sensor_cam)
    assert set(result.per_method) == set(METHODS)
    assert result.method in METHODS
    degrees, mm = transform_error(result.T_flange_sensor, T_flange_sensor)
    assert degrees < 1e-6 and mm < 1e-5
    assert is_rigid(result.T_flange_sensor)
    for spread_mm, spread_deg in result.per_method.values():
        assert spread_mm < 1e-3 and spread_deg < 1e-4
    assert result.spread_mm < 1e-5


def test_noisy_poses_keep_the_method_that_holds_the_target_stillest(rig_truth):
    T_flange_sensor, T_sensor_cam = rig_truth
    rng = np.random.default_rng(2)
    flange, target = synthetic_views(rng, 12, T_flange_sensor, T_sensor_cam)
    noisy = [T @ random_transform(rng, 0.05, 0.3) for T in target]
    result = calibrate_handeye(flange, noisy, T_sensor_cam)
    assert (result.spread_mm, result.spread_deg) == min(result.per_method.values())
    assert result.per_method[result.method] == (result.spread_mm, result.spread_deg)
    assert target_spread(
        flange, [T_sensor_cam @ T for T in noisy], result.T_flange_sensor
    ) == pytest.approx((result.spread_mm, result.spread_deg))
    degrees, mm = transform_error(result.T_flange_sensor, T_flange_sensor)
    assert degrees < 0.2 and mm < 2.0
    assert result.spread_mm > 0.01  # the noise is there to be seen


def test_one_transform_or_one_per_view_is_the_same(rig_truth):
    T_flange_sensor, T_sensor_cam = rig_truth
    flange, target = synthetic_views(np.random.default_rng(3), 6, T_flange_sensor, T_sensor_cam)
    single = calibrate_handeye(flange, target, T_sensor_cam)
    per_view = calibrate_handeye(flange, target, [T_sensor_cam] * 6)
    assert np.array_equal(single.T_flange_sensor, per_view.T_flange_sensor)


def test_bad_inputs_are_refused(rig_truth):
    T_flange_sensor, T_sensor_cam = rig_truth
    flange, target = synthetic_views(np.random.default_rng(4), 5, T_flange_sensor, T_sensor_cam)
    with pytest.raises(ValueError, match="one target pose"):
        calibrate_handeye(flange, target[:4], T_sensor_cam)
    with pytest.raises(ValueError, match="one target pose"):
        calibrate_handeye(flange, target, [T_sensor_cam] * 4)
    with pytest.raises(ValueError, match="at least 3"):
        calibrate_handeye(flange[:2], target[:2], T_sensor_cam)


@pytest.fixture(scope="module")
def session():
    return calibration_session()


@pytest.mark.parametrize("cameras", [(0,), (1,), (0, 1)], ids=["cam0", "cam1", "both"])
def test_hand_eye_of_the_simulated_session_is_within_the_requirement(session, cameras):
    """Requirement: rotation within 0.1°, translation within 0.5 mm. Measured: cam0 0.022° and
    0.36 mm (HORAUD), cam1 0.013° and 0.43 mm (PARK), both cameras pooled 0.011° and 0.28 mm
    (HORAUD); the target holds still in the base frame to 0.18-0.20 mm and 0.03° RMS. Eight
    views, tilted by up to ~30° round a board lying flat; both cameras' views of one sweep are
    pooled by their T_sensor_cam."""
    rig, views = session
    used = [view for view in views if view.camera_index in cameras]
    result = calibrate_handeye(
        [view.T_world_flange for view in used],
        [view.T_cam_board for view in used],
        [rig.T_sensor_cam[view.camera_index] for view in used],
    )
    degrees, mm = transform_error(result.T_flange_sensor, rig.T_flange_sensor)
    assert degrees < 0.1 and mm < 0.5, (result.method, degrees, mm)
    assert result.spread_mm < 0.3 and result.spread_deg < 0.05
    # the true hand-eye holds the target still to 0.12-0.13 mm, the rest of the spread being
    # the detected poses' own error; no method's result reaches it (they do not minimise the
    # spread), but the chosen one comes within 0.06 mm of it
    true_spread = target_spread(
        [view.T_world_flange for view in used],
        [rig.T_sensor_cam[view.camera_index] @ view.T_cam_board for view in used],
        rig.T_flange_sensor,
    )
    assert true_spread[0] < 0.15 and result.spread_mm < true_spread[0] + 0.1
