"""Hand–eye calibration: where the sensor sits on the robot, from views of a calibration target
at known robot poses, as ROS-Industrial's calibration and OpenCV's samples do it.

Two set-ups (``MOUNTS``):

- ``eye_in_hand``: the sensor rides on the flange and the target stands still in the robot's
  base frame; the unknowns are ``T_flange_sensor`` and ``T_base_target``.
- ``eye_to_hand``: the sensor stands in the cell and the target rides on the flange; the
  unknowns are ``T_base_sensor`` and ``T_flange_target``.

In both, the sensor's pose in the frame it is mounted on is ``T_mount_sensor`` and the target's
in the frame that holds it ``T_holder_target``, and each view i, at flange pose
``T_base_flange[i]`` and seen by a camera at ``T_sensor_cam`` in the sensor frame, predicts the
target in that camera as

    eye_in_hand: T_cam_target = T_sensor_cam⁻¹ · T_flange_sensor⁻¹ · T_base_flange⁻¹ · T_base_target
    eye_to_hand: T_cam_target = T_sensor_cam⁻¹ · T_base_sensor⁻¹ · T_base_flange · T_flange_target

Every method of ``cv2.calibrateHandEye`` gives a closed-form start from the views' own board
poses (PnP); each start is refined by nonlinear least squares on the reprojection error of the
board's corners in every view (``scipy.optimize.least_squares``, a soft-L1 loss of 1 px scale),
and the refined answer with the least reprojection error is kept. A view whose reprojection
RMS is more than ``outlier_factor`` times the median (and more than a pixel) is dropped and
named, the worst first, and the rest solved again, until none is. Lengths in mm, pixels in px.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from stripescan.utils.transforms import invert

from .camera_model import CameraModel
from .targets import Detection, board_pose

MOUNTS = ("eye_in_hand", "eye_to_hand")

#: cv2.calibrateHandEye's methods, by the name reported in HandEyeResult.start.
METHODS: dict[str, int] = {
    "TSAI": cv2.CALIB_HAND_EYE_TSAI,
    "PARK": cv2.CALIB_HAND_EYE_PARK,
    "HORAUD": cv2.CALIB_HAND_EYE_HORAUD,
    "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
#: Three views (two relative motions about different axes) are the fewest that fix the result.
MIN_VIEWS = 3
_LOSS_SCALE_PX = 1.0  # residuals beyond about this count less than their square (soft L1)
_OUTLIER_FLOOR_PX = 1.0  # a view this close is never an outlier, whatever the median


@dataclass(frozen=True, eq=False)
class HandEyeView:
    """One view: the flange pose ``T_base_flange`` (4x4, mm) the robot reported, the board
    found in one camera's image, that camera's model and its ``T_sensor_cam`` (4x4, mm)."""

    name: str
    T_base_flange: np.ndarray
    detection: Detection
    camera: CameraModel
    T_sensor_cam: np.ndarray


@dataclass(frozen=True, eq=False)
class HandEyeResult:
    """The hand–eye transform and how well the views agree with it.

    ``T_mount_sensor`` (4x4, mm): the sensor's pose on what carries it, the flange
    (``T_flange_sensor``, eye-in-hand) or the robot's base (``T_base_sensor``, eye-to-hand);
    ``T_holder_target`` the target's pose in the base (eye-in-hand) or on the flange
    (eye-to-hand). ``rms_px``: the RMS reprojection error (px) of the corners of the views
    kept; ``per_view_px``: each view's, the dropped ones too. ``pose_error``: per view kept,
    how far the target pose the solution predicts in its camera lies from the view's own PnP
    pose, (mm, deg); ``mean_pose_error_mm`` and ``mean_pose_error_deg`` their means. ``start``:
    the closed-form method whose start the refinement kept; ``per_method``: each method's
    reprojection RMS (px) as it came and once refined. ``dropped``: outlier views, by name.
    """

    mount: str
    T_mount_sensor: np.ndarray
    T_holder_target: np.ndarray
    rms_px: float
    per_view_px: dict[str, float]
    pose_error: dict[str, tuple[float, float]]
    mean_pose_error_mm: float
    mean_pose_error_deg: float
    start: str
    per_method: dict[str, tuple[float, float]]
    dropped: tuple[str, ...]


def calibrate_handeye(
    views: Sequence[HandEyeView],
    *,
    mount: str = "eye_in_hand",
    outlier_factor: float = 2.0,
    max_dropped_fraction: float = 0.25,
) -> HandEyeResult:
    """The hand–eye transform of ``mount`` from ``views`` (see the module docstring).

    Views of several cameras of one sensor are pooled through their ``T_sensor_cam``. Every
    view's board must be the same physical target frame: a chessboard looks alike after a half
    turn, and a pose of the turned board is another target to this solver. ValueError for an
    unknown mount, fewer than :data:`MIN_VIEWS` views or repeated view names, or when no method
    finds a start.
    """
    if mount not in MOUNTS:
        raise ValueError(f"mount: expected one of {', '.join(MOUNTS)}, got {mount!r}")
    names = [view.name for view in views]
    if len(set(names)) != len(names):
        raise ValueError(f"expected distinct view names, got {names}")
    if len(views) < MIN_VIEWS:
        raise ValueError(f"expected at least {MIN_VIEWS} views, got {len(views)}")
    pnp = {view.name: board_pose(view.detection, view.camera) for view in views}
    # Outliers one at a time, the worst first, each time solved again without it: a bad view
    # pulls the others' errors up while it is in.
    dropped: list[str] = []
    kept = list(views)
    while True:
        solved = _solve(kept, mount, pnp)
        errors = _per_view_rms(views, mount, solved[0], solved[1])
        kept_errors = {view.name: errors[view.name] for view in kept}
        worst = max(kept_errors, key=kept_errors.get)
        limit = max(
            outlier_factor * float(np.median(list(kept_errors.values()))), _OUTLIER_FLOOR_PX
        )
        if kept_errors[worst] <= limit or len(dropped) + 1 > max_dropped_fraction * len(views):
            break
        dropped.append(worst)
        kept = [view for view in kept if view.name != worst]
    T_mount_sensor, T_holder_target, start, per_method = solved
    pose_error = {
        view.name: _pose_difference(
            _predicted(view, mount, T_mount_sensor, T_holder_target), pnp[view.name]
        )
        for view in kept
    }
    residuals = _residuals(_parameters(T_mount_sensor, T_holder_target), kept, mount)
    return HandEyeResult(
        mount=mount,
        T_mount_sensor=T_mount_sensor,
        T_holder_target=T_holder_target,
        rms_px=_rms(residuals),
        per_view_px=errors,
        pose_error=pose_error,
        mean_pose_error_mm=float(np.mean([mm for mm, _ in pose_error.values()])),
        mean_pose_error_deg=float(np.mean([deg for _, deg in pose_error.values()])),
        start=start,
        per_method=per_method,
        dropped=tuple(dropped),
    )


def _solve(
    views: Sequence[HandEyeView], mount: str, pnp: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, str, dict[str, tuple[float, float]]]:
    """T_mount_sensor and T_holder_target refined from every closed-form start, the one of the
    least reprojection error, its start's name, and each start's RMS (px) before and after;
    ``pnp`` holds each view's own T_cam_target."""
    # The motions calibrateHandEye takes as the gripper's: the flange in the base where the
    # sensor rides on it, the base seen from the flange where the target does.
    moving = [_robot_motion(view, mount) for view in views]
    in_sensor = [view.T_sensor_cam @ pnp[view.name] for view in views]
    best: tuple[float, np.ndarray, np.ndarray, str] | None = None
    per_method: dict[str, tuple[float, float]] = {}
    for name, method in METHODS.items():
        try:
            X = _closed_form(moving, in_sensor, method)
        except cv2.error:
            continue  # a degenerate motion set for this method; the others may still solve it
        if not np.all(np.isfinite(X)):
            continue
        Y = _mean_pose([M @ X @ B for M, B in zip(moving, in_sensor, strict=True)])
        before = _rms(_residuals(_parameters(X, Y), views, mount))
        fit = least_squares(
            _residuals,
            _parameters(X, Y),
            args=(views, mount),
            loss="soft_l1",
            f_scale=_LOSS_SCALE_PX,
            x_scale="jac",
        )
        after = _rms(fit.fun)
        per_method[name] = (before, after)
        if best is None or fit.cost < best[0]:
            X, Y = _transforms(fit.x)
            best = (fit.cost, X, Y, name)
    if best is None:
        raise ValueError("no cv2.calibrateHandEye method found a start for the hand–eye")
    _, X, Y, start = best
    return X, Y, start, per_method


def _robot_motion(view: HandEyeView, mount: str) -> np.ndarray:
    """The view's robot pose as the predicted chain takes it: T_base_flange eye-in-hand, its
    inverse eye-to-hand."""
    F = np.asarray(view.T_base_flange, dtype=np.float64)
    return F if mount == "eye_in_hand" else invert(F)


def _closed_form(moving: list[np.ndarray], in_sensor: list[np.ndarray], method: int) -> np.ndarray:
    """T_mount_sensor (4x4) by one ``cv2.calibrateHandEye`` method. OpenCV's "gripper" poses
    are ``moving``, its "cam" frame the sensor's, where the target poses ``in_sensor`` are."""
    R, t = cv2.calibrateHandEye(
        [M[:3, :3] for M in moving],
        [M[:3, 3] for M in moving],
        [B[:3, :3] for B in in_sensor],
        [B[:3, 3] for B in in_sensor],
        method=method,
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t.reshape(3)
    return T


def _predicted(view: HandEyeView, mount: str, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """T_cam_target of ``view`` by the solution (X = T_mount_sensor, Y = T_holder_target)."""
    return invert(view.T_sensor_cam) @ invert(X) @ invert(_robot_motion(view, mount)) @ Y


def _residuals(parameters: np.ndarray, views: Sequence[HandEyeView], mount: str) -> np.ndarray:
    """The reprojection errors (px, u and v of every corner of every view) of a solution."""
    X, Y = _transforms(parameters)
    return np.concatenate([_view_residuals(view, mount, X, Y).ravel() for view in views])


def _view_residuals(view: HandEyeView, mount: str, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    T = _predicted(view, mount, X, Y)
    corners = view.detection.object_points @ T[:3, :3].T + T[:3, 3]
    return view.camera.project(corners) - view.detection.image_points


def _per_view_rms(
    views: Sequence[HandEyeView], mount: str, X: np.ndarray, Y: np.ndarray
) -> dict[str, float]:
    return {view.name: _rms(_view_residuals(view, mount, X, Y).ravel()) for view in views}


def _rms(residuals: np.ndarray) -> float:
    """RMS distance (px) of corners from their residuals, u and v interleaved."""
    return math.sqrt(2.0 * float(np.mean(residuals**2)))


def _parameters(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """(12,): X's and Y's rotation vectors (rad) and translations (mm)."""
    return np.concatenate(
        [Rotation.from_matrix(X[:3, :3]).as_rotvec(), X[:3, 3]]
        + [Rotation.from_matrix(Y[:3, :3]).as_rotvec(), Y[:3, 3]]
    )


def _transforms(parameters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    found = []
    for k in (0, 6):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(parameters[k : k + 3]).as_matrix()
        T[:3, 3] = parameters[k + 3 : k + 6]
        found.append(T)
    return found[0], found[1]


def _mean_pose(poses: list[np.ndarray]) -> np.ndarray:
    """The mean of rigid transforms: the rotations' chordal mean, the translations' mean."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_matrix(np.array([P[:3, :3] for P in poses])).mean().as_matrix()
    T[:3, 3] = np.mean([P[:3, 3] for P in poses], axis=0)
    return T


def _pose_difference(T: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """(mm, deg) between two poses: their origins' distance and the angle between them."""
    angle = Rotation.from_matrix(reference[:3, :3].T @ T[:3, :3]).magnitude()
    return float(np.linalg.norm(T[:3, 3] - reference[:3, 3])), math.degrees(angle)
