"""Stereo extrinsics of two calibrated cameras from board views seen by both
(``cv2.stereoCalibrate``, or ``cv2.fisheye.stereoCalibrate`` for equidistant cameras, with
the intrinsics fixed), and how well the pair rectifies (``calibration.rectification``).

``T_cam0_cam1`` (4x4, mm) maps points in cam1's optical frame into cam0's:
x_cam0 = T_cam0_cam1 @ x_cam1. Pixels are distorted image coordinates (px).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from stripescan.utils.transforms import invert

from .camera_model import FISHEYE, CameraModel
from .rectification import stereo_rectification
from .targets import Detection, ViewSet, board_pose

#: How a cam0 view name is paired with a cam1 view name: a mapping, a function (None for no
#: partner) or, when None, the same name.
PairNames = Mapping[str, str] | Callable[[str], str | None] | None

# Fewer common corners than this give no useful constraint on a view's pose.
_MIN_COMMON_CORNERS = 6


@dataclass(frozen=True, eq=False)
class StereoResult:
    """The outcome of :func:`calibrate_stereo`.

    ``T_cam0_cam1``: 4x4 mm, x_cam0 = T_cam0_cam1 @ x_cam1; ``rms_px``: stereoCalibrate's RMS
    reprojection error over both cameras; ``epipolar_px``: mean absolute distance (px, in the
    undistorted images) of the corners to the epipolar lines of their partners, both ways;
    ``rectified_row_px``: mean absolute difference of the rows of each corner and its partner
    in the rectified images (ROS camera_calibration's epipolar figure); ``baseline_mm``: the
    distance between the cameras' centres; ``views``: the pairs used, by the cam0 view name.
    """

    T_cam0_cam1: np.ndarray
    rms_px: float
    epipolar_px: float
    rectified_row_px: float
    baseline_mm: float
    views: tuple[str, ...]


def _partner(pair_names: PairNames, name: str) -> str | None:
    if pair_names is None:
        return name
    if callable(pair_names):
        return pair_names(name)
    return pair_names.get(name)


def _half_turned(detection: Detection) -> Detection:
    """The same corners labelled from the other end of a full grid (id k <-> N-1-k)."""
    return Detection(
        detection.name,
        detection.image_points[::-1].copy(),
        detection.object_points,
        detection.ids,
        detection.image_size,
    )


def _is_full_grid(detection: Detection) -> bool:
    return np.array_equal(detection.ids, np.arange(len(detection.ids)))


def _relative(
    d0: Detection, d1: Detection, camera0: CameraModel, camera1: CameraModel
) -> np.ndarray:
    """T_cam0_cam1 (4x4, mm) implied by one pair's two board poses."""
    return board_pose(d0, camera0) @ invert(board_pose(d1, camera1))


def _rotation_deg(A: np.ndarray, B: np.ndarray) -> float:
    cosine = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def _settle_half_turns(
    pairs: list[tuple[Detection, Detection]], camera0: CameraModel, camera1: CameraModel
) -> list[tuple[Detection, Detection]]:
    """Relabel cam1's corners where the two cameras started a symmetric grid from opposite ends.

    A chessboard's corner order is fixed per image (calibration.targets), so the two cameras can
    disagree. The true T_cam0_cam1 is the same in every pair; a mislabelled pair's board poses
    differ by a half turn about the board normal. Each pair offers two candidates (as detected,
    and cam1 half-turned); the candidate most pairs agree with (within 5 degrees) is taken as
    the reference and each pair keeps the labelling nearer to it.
    """
    options = []
    for d0, d1 in pairs:
        choices = [(d0, d1)]
        if _is_full_grid(d0) and _is_full_grid(d1):
            choices.append((d0, _half_turned(d1)))
        options.append([(choice, _relative(*choice, camera0, camera1)) for choice in choices])
    candidates = [T for choices in options for _, T in choices]

    def support(T_ref: np.ndarray) -> int:
        return sum(any(_rotation_deg(T, T_ref) < 5.0 for _, T in choices) for choices in options)

    reference = max(candidates, key=support)
    return [
        min(choices, key=lambda option: _rotation_deg(option[1], reference))[0]
        for choices in options
    ]


def _common(d0: Detection, d1: Detection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Object points (mm) and both cameras' image points (px) of the corner ids both found."""
    _, i0, i1 = np.intersect1d(d0.ids, d1.ids, return_indices=True)
    return d0.object_points[i0], d0.image_points[i0], d1.image_points[i1]


def _epipolar_figures(
    T_cam0_cam1: np.ndarray,
    camera0: CameraModel,
    camera1: CameraModel,
    pixels0: np.ndarray,
    pixels1: np.ndarray,
) -> tuple[float, float]:
    """How far the corners keep to the pair's epipolar geometry (px): the mean |distance| of
    undistorted corners to their partners' epipolar lines (each camera's undistorted image
    drawn through its own K), and the mean |row difference| of corner and partner in the
    rectified images (nan for a pair without them)."""
    T_cam1_cam0 = invert(T_cam0_cam1)
    tx, ty, tz = T_cam1_cam0[:3, 3]
    essential = np.array([[0.0, -tz, ty], [tz, 0.0, -tx], [-ty, tx, 0.0]]) @ T_cam1_cam0[:3, :3]
    F = np.linalg.inv(camera1.K).T @ essential @ np.linalg.inv(camera0.K)
    h0 = np.column_stack((camera0.undistort(pixels0), np.ones(len(pixels0)))) @ camera0.K.T
    h1 = np.column_stack((camera1.undistort(pixels1), np.ones(len(pixels1)))) @ camera1.K.T
    lines1 = h0 @ F.T  # in image 1, of the cam0 corners
    lines0 = h1 @ F  # in image 0, of the cam1 corners
    d1 = np.abs(np.sum(lines1 * h1, axis=1)) / np.hypot(lines1[:, 0], lines1[:, 1])
    d0 = np.abs(np.sum(lines0 * h0, axis=1)) / np.hypot(lines0[:, 0], lines0[:, 1])
    epipolar = float(np.mean(np.concatenate((d0, d1))))
    pair = stereo_rectification(camera0, camera1, T_cam0_cam1)
    if pair is None:
        return epipolar, float("nan")
    rows0 = pair[0].pixels(camera0, pixels0)[:, 1]
    rows1 = pair[1].pixels(camera1, pixels1)[:, 1]
    return epipolar, float(np.nanmean(np.abs(rows0 - rows1)))


def _stereo_calibrate(
    objects: list[np.ndarray],
    pixels0: list[np.ndarray],
    pixels1: list[np.ndarray],
    camera0: CameraModel,
    camera1: CameraModel,
) -> tuple[float, np.ndarray]:
    """OpenCV's stereo calibration with both cameras' intrinsics fixed: the RMS reprojection
    error (px) and T_cam1_cam0 (4x4, mm; OpenCV's (R, T) map cam0 points into cam1)."""
    # Copies: OpenCV writes the (fixed) intrinsics back, and the models' arrays are read-only.
    intrinsics = (camera0.K.copy(), camera0.dist.copy(), camera1.K.copy(), camera1.dist.copy())
    size = (camera0.width, camera0.height)
    if camera0.distortion_model == FISHEYE:
        criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
        rms, _, _, _, _, R, t, *_ = cv2.fisheye.stereoCalibrate(
            [o.reshape(-1, 1, 3).astype(np.float64) for o in objects],
            [p.reshape(-1, 1, 2).astype(np.float64) for p in pixels0],
            [p.reshape(-1, 1, 2).astype(np.float64) for p in pixels1],
            *intrinsics,
            size,
            flags=cv2.fisheye.CALIB_FIX_INTRINSIC,
            criteria=criteria,
        )
    else:
        rms, _, _, _, _, R, t, *_ = cv2.stereoCalibrate(
            [o.astype(np.float32) for o in objects],
            [p.astype(np.float32).reshape(-1, 1, 2) for p in pixels0],
            [p.astype(np.float32).reshape(-1, 1, 2) for p in pixels1],
            *intrinsics,
            size,
            flags=cv2.CALIB_FIX_INTRINSIC,
        )
    T_cam1_cam0 = np.eye(4)
    T_cam1_cam0[:3, :3] = R
    T_cam1_cam0[:3, 3] = np.reshape(t, 3)
    return float(rms), T_cam1_cam0


def calibrate_stereo(
    views0: ViewSet,
    views1: ViewSet,
    camera0: CameraModel,
    camera1: CameraModel,
    *,
    pair_names: PairNames = None,
) -> StereoResult:
    """T_cam0_cam1 from the views both cameras saw, the intrinsics held fixed.

    Each cam0 detection is paired with the cam1 detection named by ``pair_names`` (see
    :data:`PairNames`); a pair uses only the corner ids both found (at least 6). Raises
    ValueError when no pair is left.
    """
    by_name = {d.name: d for d in views1.detections}
    pairs = []
    for d0 in views0.detections:
        d1 = by_name.get(_partner(pair_names, d0.name) or "")
        if d1 is not None and len(np.intersect1d(d0.ids, d1.ids)) >= _MIN_COMMON_CORNERS:
            pairs.append((d0, d1))
    if not pairs:
        raise ValueError(
            f"no view pairs with {_MIN_COMMON_CORNERS} or more common corners between "
            f"{camera0.name} and {camera1.name}"
        )
    pairs = _settle_half_turns(pairs, camera0, camera1)
    objects, pixels0, pixels1 = zip(*(_common(d0, d1) for d0, d1 in pairs), strict=True)
    rms, T_cam1_cam0 = _stereo_calibrate(
        list(objects), list(pixels0), list(pixels1), camera0, camera1
    )
    T_cam0_cam1 = invert(T_cam1_cam0)
    epipolar, rectified_row = _epipolar_figures(
        T_cam0_cam1, camera0, camera1, np.concatenate(pixels0), np.concatenate(pixels1)
    )
    return StereoResult(
        T_cam0_cam1=T_cam0_cam1,
        rms_px=rms,
        epipolar_px=epipolar,
        rectified_row_px=rectified_row,
        baseline_mm=float(np.linalg.norm(T_cam0_cam1[:3, 3])),
        views=tuple(d0.name for d0, _ in pairs),
    )
