"""Hand–eye calibration: the sensor's pose on the robot's flange from views of a fixed target.

Each view pairs the flange pose in the robot's base frame, ``T_base_flange`` (from the robot),
with the target's pose in one camera's optical frame, ``T_cam_target`` (from the board's
detection), and ``T_sensor_cam`` takes the latter to the sensor frame. The target stays put, so
T_base_flange · T_flange_sensor · T_sensor_cam · T_cam_target is the same for every view;
``cv2.calibrateHandEye`` solves for T_flange_sensor with each of its methods, and the one whose
result holds the target stillest in the base frame is kept. Lengths in mm
(OpenCV takes translations in any unit and returns them in the same).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

#: cv2.calibrateHandEye's methods, by the name reported in HandEyeResult.method.
METHODS: dict[str, int] = {
    "TSAI": cv2.CALIB_HAND_EYE_TSAI,
    "PARK": cv2.CALIB_HAND_EYE_PARK,
    "HORAUD": cv2.CALIB_HAND_EYE_HORAUD,
    "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
#: Three views (two relative motions about different axes) are the fewest that fix the result.
MIN_VIEWS = 3


@dataclass(frozen=True, eq=False)
class HandEyeResult:
    """The hand–eye transform and how well it holds the target still.

    ``T_flange_sensor`` (4x4, mm) maps the sensor frame to the flange frame. ``method`` is the
    chosen ``cv2.calibrateHandEye`` method (a key of :data:`METHODS`). ``spread_mm``: RMS
    distance (mm) of the target's origin in the base frame, view by view, from its mean;
    ``spread_deg``: RMS angle (deg) of the target's orientation from its mean orientation;
    both with the chosen result. ``per_method``: every method's (spread_mm, spread_deg).
    """

    T_flange_sensor: np.ndarray
    method: str
    spread_mm: float
    spread_deg: float
    per_method: dict[str, tuple[float, float]]


def target_spread(
    T_base_flange: list[np.ndarray], T_sensor_target: list[np.ndarray], T_flange_sensor: np.ndarray
) -> tuple[float, float]:
    """(mm, deg) RMS spread of the target's poses in the base frame over the views,
    T_base_flange · T_flange_sensor · T_sensor_target: of the origins about their mean, and of
    the orientations about their mean (``scipy.spatial.transform.Rotation.mean``)."""
    poses = np.array(
        [F @ T_flange_sensor @ C for F, C in zip(T_base_flange, T_sensor_target, strict=True)]
    )
    origins = poses[:, :3, 3]
    spread_mm = math.sqrt(np.mean(np.sum((origins - origins.mean(axis=0)) ** 2, axis=1)))
    rotations = Rotation.from_matrix(poses[:, :3, :3])
    angles = (rotations.mean().inv() * rotations).magnitude()
    return spread_mm, math.degrees(math.sqrt(np.mean(angles**2)))


def _solve(
    T_base_flange: list[np.ndarray], T_sensor_target: list[np.ndarray], method: int
) -> np.ndarray:
    """T_flange_sensor (4x4) by one ``cv2.calibrateHandEye`` method. OpenCV's "gripper" is our
    flange and its "cam" whatever frame the target poses are given in, here the sensor's."""
    R, t = cv2.calibrateHandEye(
        [F[:3, :3] for F in T_base_flange],
        [F[:3, 3] for F in T_base_flange],
        [C[:3, :3] for C in T_sensor_target],
        [C[:3, 3] for C in T_sensor_target],
        method=method,
    )
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t.reshape(3)
    return T


def calibrate_handeye(
    T_base_flange: list[np.ndarray],
    T_cam_target: list[np.ndarray],
    T_sensor_cam: np.ndarray | list[np.ndarray],
) -> HandEyeResult:
    """T_flange_sensor (4x4, mm) from paired flange poses in the base frame and target poses in
    a camera's optical frame, that camera being at ``T_sensor_cam`` in the sensor frame.

    ``T_sensor_cam`` is one 4x4 for views of one camera, or one per view, so that both cameras'
    views of the same target pose can be pooled (the target poses are taken to the sensor
    frame, T_sensor_cam · T_cam_target, and the hand–eye solved for the sensor directly).
    Every target pose must name the same physical board frame: a chessboard looks alike after
    a half turn, and a pose of the turned board is a different target to this solver.

    Every method of :data:`METHODS` is run; the result is the one with the smallest
    ``spread_mm`` of the target in the base frame (a rotation error of the hand–eye also moves
    the target by the lever arm, so the position spread reflects both), ties going to the
    smaller ``spread_deg``. A method that fails or returns non-finite numbers is left out of
    ``per_method``. ValueError for unequal lists, fewer than :data:`MIN_VIEWS` views, or no
    method succeeding.
    """
    count = len(T_base_flange)
    sensor_cam = np.asarray(T_sensor_cam, dtype=np.float64)
    if sensor_cam.shape == (4, 4):
        sensor_cam = np.broadcast_to(sensor_cam, (count, 4, 4))
    if len(T_cam_target) != count or sensor_cam.shape != (count, 4, 4):
        raise ValueError(
            f"T_base_flange, T_cam_target, T_sensor_cam: expected one target pose (and one "
            f"T_sensor_cam, or a single one) per flange pose, got {count}, {len(T_cam_target)} "
            f"and {sensor_cam.shape}"
        )
    if count < MIN_VIEWS:
        raise ValueError(f"expected at least {MIN_VIEWS} views, got {count}")
    flange = [np.asarray(F, dtype=np.float64) for F in T_base_flange]
    target = [
        S @ np.asarray(C, dtype=np.float64) for S, C in zip(sensor_cam, T_cam_target, strict=True)
    ]
    solutions: dict[str, np.ndarray] = {}
    per_method: dict[str, tuple[float, float]] = {}
    for name, method in METHODS.items():
        try:
            T_flange_sensor = _solve(flange, target, method)
        except cv2.error:
            continue  # a degenerate motion set for this method; the others may still solve it
        if not np.all(np.isfinite(T_flange_sensor)):
            continue
        solutions[name] = T_flange_sensor
        per_method[name] = target_spread(flange, target, T_flange_sensor)
    if not solutions:
        raise ValueError("no cv2.calibrateHandEye method found a hand–eye transform")
    best = min(per_method, key=lambda name: per_method[name])
    return HandEyeResult(
        T_flange_sensor=solutions[best],
        method=best,
        spread_mm=per_method[best][0],
        spread_deg=per_method[best][1],
        per_method=per_method,
    )
