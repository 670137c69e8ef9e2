"""The two cameras' points of one laser: confirmed, seen by one camera, or contradicted."""

from __future__ import annotations

import numpy as np

from stripescan.calibration.rig_calibration import LaserPlane
from stripescan.triangulation.consistency import (
    CONFIRMED,
    CONTRADICTED,
    SEEN_ONCE,
    FanCoordinates,
    cross_check,
)

PLANE = LaserPlane(0, np.array([0.9659258262890683, 0.0, 0.25881904510252074]), -28.98)
FAN = FanCoordinates.of(PLANE)


def fan_points(angles_deg: np.ndarray, ranges_mm: np.ndarray) -> np.ndarray:
    """Points (sensor frame, mm) on the laser plane at these fan angles and ranges."""
    angles = np.radians(angles_deg)[:, None]
    directions = np.cos(angles) * FAN.ahead + np.sin(angles) * FAN.across
    return FAN.apex + ranges_mm[:, None] * directions


def test_fan_coordinates_lie_in_the_plane_and_invert():
    angles, ranges = np.linspace(-30, 30, 61), np.linspace(500, 900, 61)
    points = fan_points(angles, ranges)
    np.testing.assert_allclose(PLANE.signed_distance(points), 0.0, atol=1e-9)
    angle, range_mm = FAN(points)
    np.testing.assert_allclose(np.degrees(angle), angles, atol=1e-9)
    np.testing.assert_allclose(range_mm, ranges, atol=1e-9)
    assert FAN.ahead[2] > 0.9, "the fan's middle ray points forward, along the sensor's z"


def test_same_points_seen_from_both_cameras_are_confirmed():
    rng = np.random.default_rng(3)
    angles = np.arange(-20, 20, 0.08)
    surface = 700 + 40 * np.sin(np.radians(angles) * 5)
    a = fan_points(angles, surface + rng.normal(0, 0.5, len(angles)))
    b = fan_points(angles + 0.02, surface + rng.normal(0, 0.5, len(angles)))
    verdict_a, verdict_b = cross_check(a, b, PLANE)
    assert np.all(verdict_a == CONFIRMED) and np.all(verdict_b == CONFIRMED)


def test_a_hidden_part_is_seen_once_and_a_reflection_contradicted():
    angles = np.arange(-20, 20, 0.08)
    surface = np.full(len(angles), 700.0)
    hidden = (angles > 5) & (angles < 10)  # behind an obstacle from camera b
    reflection = (angles > -10) & (angles < -8)  # camera b sees a mirror image farther away
    a = fan_points(angles, surface)
    b_ranges = np.where(reflection, surface + 60.0, surface)
    b = fan_points(angles[~hidden], b_ranges[~hidden])
    verdict_a, verdict_b = cross_check(a, b, PLANE)
    # Within the angle tolerance (0.1°) of a region's edge, the neighbour across it decides.
    inner_hidden = (angles > 5.1) & (angles < 9.9)
    inner_reflection = (angles > -9.9) & (angles < -8.1)
    plain = ~hidden & ~reflection & ~((angles > 4.9) & (angles < 10.1))
    plain &= ~((angles > -10.1) & (angles < -7.9))
    assert np.all(verdict_a[inner_hidden] == SEEN_ONCE)
    assert np.all(verdict_a[inner_reflection] == CONTRADICTED)
    assert np.all(verdict_a[plain] == CONFIRMED)
    b_reflection = reflection[~hidden]
    b_inner = inner_reflection[~hidden]
    assert np.all(verdict_b[b_inner] == CONTRADICTED)
    assert np.all(verdict_b[~b_reflection] == CONFIRMED)


def test_no_points_from_the_other_camera_means_seen_once():
    a = fan_points(np.array([0.0, 1.0]), np.array([700.0, 710.0]))
    verdict_a, verdict_b = cross_check(a, np.empty((0, 3)), PLANE)
    assert verdict_a.tolist() == [SEEN_ONCE, SEEN_ONCE] and len(verdict_b) == 0
