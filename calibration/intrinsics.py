"""Intrinsic calibration of one camera from board detections (``cv2.calibrateCamera``, or
``cv2.fisheye.calibrate`` for the equidistant model).

Pixels (px) throughout; board points in mm, which fixes the unit of the (unused) view poses
only: K and the distortion do not depend on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .camera_model import DISTORTION_MODELS, FISHEYE, CameraModel
from .targets import Detection, ViewSet

#: Cells per image side for :attr:`IntrinsicsResult.coverage`.
COVERAGE_CELLS = 10

# calibrateCamera needs several views of a planar board to separate focal length from distance.
_MIN_VIEWS = 3

# Flags that give more than 8 distortion coefficients, which CameraModel has no model for.
_UNSUPPORTED_FLAGS = cv2.CALIB_THIN_PRISM_MODEL | cv2.CALIB_TILTED_MODEL


@dataclass(frozen=True, eq=False)
class IntrinsicsResult:
    """The outcome of :func:`calibrate_intrinsics`.

    ``camera``: K and distortion in the model asked for; ``rms_px``: OpenCV's RMS
    reprojection error of the final calibration; ``per_view_px``: RMS per view used, by name;
    ``dropped``: outlier views removed before the final calibration; ``not_found``: views
    without the board; ``coverage``: fraction of a 10x10 grid of image cells holding at least
    one corner of the views used.
    """

    camera: CameraModel
    rms_px: float
    per_view_px: dict[str, float]
    dropped: tuple[str, ...]
    not_found: tuple[str, ...]
    coverage: float


@dataclass(frozen=True)
class _Fit:
    rms_px: float
    K: np.ndarray
    dist: np.ndarray
    per_view_px: np.ndarray


def _fit(
    detections: list[Detection],
    image_size: tuple[int, int],
    model: str,
    flags: int,
    criteria: tuple[int, int, float] | None,
) -> _Fit:
    objects = [d.object_points.astype(np.float64).reshape(-1, 1, 3) for d in detections]
    pixels = [d.image_points.astype(np.float64).reshape(-1, 1, 2) for d in detections]
    extra = {} if criteria is None else {"criteria": criteria}
    if model != FISHEYE:
        # With FIX_ASPECT_RATIO OpenCV keeps fx/fy of the initial matrix: the identity gives 1.
        rms, K, dist, _, _, _, _, per_view = cv2.calibrateCameraExtended(
            [o.astype(np.float32) for o in objects],
            [p.astype(np.float32) for p in pixels],
            image_size,
            np.eye(3),
            None,
            flags=flags,
            **extra,
        )
        return _Fit(float(rms), K, dist.reshape(-1)[: DISTORTION_MODELS[model]], per_view.ravel())
    # The fisheye calibration reports no per-view error: each view is reprojected through the
    # model it found, with the board poses it found.
    flags |= cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    rms, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(
        objects, pixels, image_size, None, None, flags=flags, **extra
    )
    camera = CameraModel("fit", *image_size, K, dist.reshape(-1), FISHEYE)
    per_view = [
        _rms_px(camera, board.reshape(-1, 3) @ cv2.Rodrigues(r)[0].T + t.reshape(3), seen)
        for board, seen, r, t in zip(objects, pixels, rvecs, tvecs, strict=True)
    ]
    return _Fit(float(rms), K, dist.reshape(-1), np.array(per_view))


def _rms_px(camera: CameraModel, points_cam: np.ndarray, seen: np.ndarray) -> float:
    """RMS distance (px) of ``points_cam`` (N, 3) mm projected by ``camera`` from ``seen``."""
    error = camera.project(points_cam) - seen.reshape(-1, 2)
    return math.sqrt(float(np.mean(np.sum(error**2, axis=1))))


def coverage(detections: list[Detection], image_size: tuple[int, int]) -> float:
    """Fraction of a COVERAGE_CELLS x COVERAGE_CELLS grid of image cells holding a corner."""
    width, height = image_size
    if not detections:
        return 0.0
    points = np.concatenate([d.image_points for d in detections])
    # Pixel centres span -0.5 .. W-0.5 (calibration.camera_model).
    column = np.clip(((points[:, 0] + 0.5) / width * COVERAGE_CELLS).astype(int), 0, 9)
    row = np.clip(((points[:, 1] + 0.5) / height * COVERAGE_CELLS).astype(int), 0, 9)
    return len(set(zip(column.tolist(), row.tolist(), strict=True))) / COVERAGE_CELLS**2


def _outliers(
    fit: _Fit, names: list[str], outlier_factor: float, max_dropped_fraction: float
) -> list[str]:
    """Views whose RMS exceeds outlier_factor x the median, worst first, at most
    floor(max_dropped_fraction x views) of them."""
    limit = outlier_factor * float(np.median(fit.per_view_px))
    worst_first = np.argsort(-fit.per_view_px)
    candidates = [names[k] for k in worst_first if fit.per_view_px[k] > limit]
    return candidates[: math.floor(max_dropped_fraction * len(names))]


def calibrate_intrinsics(
    views: ViewSet,
    name: str,
    *,
    distortion_model: str = "plumb_bob",
    flags: int = 0,
    outlier_factor: float = 2.0,
    max_dropped_fraction: float = 0.25,
    fix_aspect_ratio: bool = False,
    criteria: tuple[int, int, float] | None = None,
) -> IntrinsicsResult:
    """Calibrate the camera called ``name`` from one camera's detections.

    ``distortion_model`` is one of ``DISTORTION_MODELS``: plumb_bob and rational_polynomial
    (CALIB_RATIONAL_MODEL) by ``cv2.calibrateCamera``, whose CALIB_* ``flags`` may be added
    (``fix_aspect_ratio`` adds CALIB_FIX_ASPECT_RATIO, with fx = fy); equidistant by
    ``cv2.fisheye.calibrate`` (skew fixed at 0), whose ``cv2.fisheye.CALIB_*`` flags may be
    added. ``criteria`` is OpenCV's termination, OpenCV's default when None. After
    a first calibration, views whose per-view RMS exceeds ``outlier_factor`` x the median are
    dropped (the worst first, at most ``max_dropped_fraction`` of the views; one round) and the
    camera is calibrated again from the rest. ``outlier_factor=math.inf`` keeps every view.

    Raises ValueError for fewer than three views, views of different image sizes, repeated
    view names, an unknown model, flags that need more than 8 distortion coefficients, or a
    fixed aspect ratio for the fisheye model (cv2.fisheye cannot fix it).
    """
    detections = list(views.detections)
    if len(detections) < _MIN_VIEWS:
        raise ValueError(
            f"{name}: expected at least {_MIN_VIEWS} views with the board, got {len(detections)}"
            f" (not found: {', '.join(views.not_found) or 'none'})"
        )
    sizes = {d.image_size for d in detections}
    if len(sizes) != 1:
        raise ValueError(f"{name}: expected views of one image size, got {sorted(sizes)}")
    names = [d.name for d in detections]
    if len(set(names)) != len(names):
        raise ValueError(f"{name}: expected distinct view names, got {names}")
    if distortion_model not in DISTORTION_MODELS:
        expected = ", ".join(DISTORTION_MODELS)
        raise ValueError(f"distortion_model: expected one of {expected}, got {distortion_model!r}")
    if distortion_model == FISHEYE:
        if fix_aspect_ratio:
            raise ValueError("fix_aspect_ratio: cv2.fisheye cannot fix the aspect ratio")
    else:
        if flags & _UNSUPPORTED_FLAGS:
            raise ValueError("flags: thin-prism and tilted models are not supported")
        if fix_aspect_ratio:
            flags |= cv2.CALIB_FIX_ASPECT_RATIO
        if distortion_model == "rational_polynomial":
            flags |= cv2.CALIB_RATIONAL_MODEL
        elif flags & cv2.CALIB_RATIONAL_MODEL:
            raise ValueError("flags: CALIB_RATIONAL_MODEL is distortion_model rational_polynomial")
    (image_size,) = sizes

    fit = _fit(detections, image_size, distortion_model, flags, criteria)
    dropped = _outliers(fit, names, outlier_factor, max_dropped_fraction)
    if dropped:
        detections = [d for d in detections if d.name not in dropped]
        fit = _fit(detections, image_size, distortion_model, flags, criteria)

    camera = CameraModel(name, *image_size, fit.K, fit.dist, distortion_model)
    return IntrinsicsResult(
        camera=camera,
        rms_px=fit.rms_px,
        per_view_px={d.name: float(e) for d, e in zip(detections, fit.per_view_px, strict=True)},
        dropped=tuple(dropped),
        not_found=views.not_found,
        coverage=coverage(detections, image_size),
    )
