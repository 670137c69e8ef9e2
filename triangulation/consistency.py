"""Cross-camera consistency of one laser's stripe points, seen by two cameras in one sweep.

A laser line diode fans its light out from one point, its apex, inside its light plane; each
ray of the fan lights one point only, the first surface it meets. So two cameras that both see
a point lit by the same fan ray must see it at the same range from the apex. Parametrise the
plane's points by their fan angle about the apex and their range from it: a point of one camera
is *confirmed* when the other camera has a point within ``angle_tolerance_deg`` of its fan
angle and ``range_tolerance_mm`` of its range, *seen once* when the other has nothing at that
fan angle (the point is hidden from it, or outside its view: the common case at obstacles),
and *contradicted* when the other camera has points at that fan angle but all at other ranges:
one of the two saw a reflection, and as neither can be told right both are rejected.

The calibration gives the plane, not the apex; it is taken as the plane's point nearest to the
sensor origin, which is within the diode's offset on the sensor head (tens of mm) of the true
apex. That error tilts fan angles by a fraction of the angle tolerance over the working range,
and a tolerance in angle, not in position, keeps the test meaningful at every range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stripescan.calibration.rig_calibration import LaserPlane

# Defaults from the simulated rig's geometry: a camera pixel spans ~0.1° and a 0.3 px centre
# error moves a point ~2 mm in range at 700 mm (7 mm/px, see geometry.mm_per_px).
ANGLE_TOLERANCE_DEG = 0.1
RANGE_TOLERANCE_MM = 4.0

CONFIRMED, SEEN_ONCE, CONTRADICTED = 0, 1, 2
VERDICT_NAMES = ("confirmed", "seen by one camera", "contradicted")


@dataclass(frozen=True)
class FanCoordinates:
    """Fan angle (rad) and range (mm) about a laser's apex, for points in the sensor frame."""

    apex: np.ndarray
    across: np.ndarray  # in-plane unit vector along the fan's spread (the sensor's y)
    ahead: np.ndarray  # in-plane unit vector along the fan's middle ray

    @classmethod
    def of(cls, plane: LaserPlane) -> FanCoordinates:
        normal = plane.normal
        apex = plane.offset_mm * normal  # the plane's point nearest the sensor origin
        y = np.array([0.0, 1.0, 0.0])
        across = y - (y @ normal) * normal
        if np.linalg.norm(across) < 1e-6:  # a plane facing the sensor's y: spread along x
            x = np.array([1.0, 0.0, 0.0])
            across = x - (x @ normal) * normal
        across /= np.linalg.norm(across)
        ahead = np.cross(normal, across)
        if ahead[2] < 0:  # the fan shines forward, along the sensor's +z
            ahead = -ahead
        return cls(apex, across, ahead)

    def __call__(self, points_sensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        relative = points_sensor - self.apex
        angle = np.arctan2(relative @ self.across, relative @ self.ahead)
        return angle, np.linalg.norm(relative, axis=1)


def cross_check(
    points_a: np.ndarray,
    points_b: np.ndarray,
    plane: LaserPlane,
    *,
    angle_tolerance_deg: float = ANGLE_TOLERANCE_DEG,
    range_tolerance_mm: float = RANGE_TOLERANCE_MM,
) -> tuple[np.ndarray, np.ndarray]:
    """Verdicts (CONFIRMED, SEEN_ONCE or CONTRADICTED) for the points (N, 3) and (M, 3) of one
    laser seen by cameras a and b in one sweep, both in the sensor frame (mm)."""
    fan = FanCoordinates.of(plane)
    angle_a, range_a = fan(points_a)
    angle_b, range_b = fan(points_b)
    tolerance = np.radians(angle_tolerance_deg)
    verdict_a = _verdicts(angle_a, range_a, angle_b, range_b, tolerance, range_tolerance_mm)
    verdict_b = _verdicts(angle_b, range_b, angle_a, range_a, tolerance, range_tolerance_mm)
    return verdict_a, verdict_b


def _verdicts(
    angle: np.ndarray,
    range_mm: np.ndarray,
    other_angle: np.ndarray,
    other_range: np.ndarray,
    angle_tolerance: float,
    range_tolerance: float,
) -> np.ndarray:
    """Each point's verdict against the other camera's points (see the module docstring)."""
    order = np.argsort(other_angle, kind="stable")
    sorted_angle, sorted_range = other_angle[order], other_range[order]
    low = np.searchsorted(sorted_angle, angle - angle_tolerance, side="left")
    high = np.searchsorted(sorted_angle, angle + angle_tolerance, side="right")
    candidates = high - low
    # Every (point, candidate) pair, flattened: point p owns candidates low[p] … high[p]-1.
    owner = np.repeat(np.arange(len(angle)), candidates)
    starts = np.repeat(low - np.cumsum(candidates) + candidates, candidates)
    candidate = starts + np.arange(len(owner))
    agrees = np.abs(sorted_range[candidate] - range_mm[owner]) <= range_tolerance
    confirmed = np.bincount(owner[agrees], minlength=len(angle)) > 0
    verdict = np.full(len(angle), CONTRADICTED, dtype=np.uint8)
    verdict[candidates == 0] = SEEN_ONCE
    verdict[confirmed] = CONFIRMED
    return verdict
