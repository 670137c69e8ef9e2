"""Laser-plane calibration: stripe points on a board of known pose, fitted by one plane.

Each view is one laser frame of one camera with the calibration board in its field of view and
the board's pose ``T_cam_board`` known (from the pattern frame: the ambient frame lit without
the laser, or a separate frame where the laser frames are taken in the dark), given as the
stripe's centres in that frame (found by the caller: the calibration workflow extracts them as
triangulation does). The centres are back-projected through the camera onto the board's plane
(z = 0 of the board frame), which gives 3D points of the laser's light plane in the camera's
optical frame (mm);
``T_sensor_cam`` carries them to the sensor frame, where the points of every view, both
cameras together, are fitted by one plane (RANSAC, then least squares on the inliers).

One board pose gives only a line of the plane; poses whose board planes differ in the sensor
frame (the board tilted, or the sensor moved around a board lying flat) make the fit
well-posed, which ``board_angle_spread_deg`` reports. Plane normals are signed so that the
offset is >= 0 (the normal points away from the frame's origin).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from stripescan.utils.transforms import transform_points

from .camera_model import CameraModel
from .planes import Plane, points_on_plane
from .rig_calibration import LaserPlane

#: Inlier distance (mm) of the calibration's plane fit: three times the 0.1 mm RMS of good
#: stripe points (simulated and FabScanPi alike), so that the 0.5-5 mm excursions where a
#: stripe runs along a boundary of the board's squares, whose black and white pull its centre
#: sideways, stay out; at 0.5 mm their edges come in and tilt the plane by 0.01°, which 500 mm
#: out is 0.1 mm of offset.
PLANE_THRESHOLD_MM = 0.3
#: Fewer board-normal directions than this apart (deg) leave the plane undetermined: all the
#: stripe lines then lie in (nearly) one board plane, which is what a fit would return.
MIN_ANGLE_SPREAD_DEG = 5.0
# Rays closer than this to the board plane meet it too far out to trust (about 1/sin of it
# per pixel of error), and the board is not seen that edge-on in a usable view.
_MIN_GRAZING_DEG = 5.0


class BoardLike(Protocol):
    """What the extent check needs of a calibration board (calibration.targets.Board)."""

    square_mm: float

    def object_points(self) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class PlaneView:
    """One laser frame of one camera, with the board's pose in it.

    ``pixels`` (N, 2) float64 are the stripe's centres in the laser frame, distorted (u, v) px.
    ``T_cam_board``
    (4x4, mm) maps the board frame to the camera's optical frame; ``T_sensor_cam`` (4x4, mm)
    the camera's frame to the sensor frame. ``camera_index`` tells the cameras apart for the
    per-camera fits; ``name`` identifies the view in reports.
    """

    name: str
    camera_index: int
    camera: CameraModel
    T_sensor_cam: np.ndarray
    T_cam_board: np.ndarray
    pixels: np.ndarray


@dataclass(frozen=True, eq=False)
class LaserPlaneResult:
    """A fitted laser plane and how well it is determined.

    ``plane`` is in the sensor frame (mm), its id the laser's. ``residual_mm``: RMS distance of
    the inlier points to the plane; ``inliers`` of ``points`` back-projected points.
    ``board_angle_spread_deg``: the largest angle between the board normals (sensor frame) of
    the views used. ``camera_disagreement_deg`` / ``_mm``: the angle between the planes fitted
    to each camera's points alone, and their distance apart along the plane's normal at the
    centroid of the inliers; None unless exactly two cameras contributed points. ``views``:
    names of the views that contributed points.
    """

    plane: LaserPlane
    residual_mm: float
    inliers: int
    points: int
    board_angle_spread_deg: float
    camera_disagreement_deg: float | None
    camera_disagreement_mm: float | None
    views: tuple[str, ...]


def board_extent_mm(board: BoardLike) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) in the board frame (mm) of the printed pattern: the inner
    corners' rectangle grown by one square on each side, the outer squares' edges. Points
    beyond lie on the margin, or off the board on whatever it stands on."""
    corners = np.asarray(board.object_points(), dtype=np.float64)
    grow = float(board.square_mm)
    low, high = corners[:, :2].min(axis=0) - grow, corners[:, :2].max(axis=0) + grow
    return float(low[0]), float(high[0]), float(low[1]), float(high[1])


def stripe_points_on_board(
    pixels: np.ndarray,
    camera: CameraModel,
    T_cam_board: np.ndarray,
    *,
    board: BoardLike | None = None,
) -> np.ndarray:
    """The stripe's points on the board plane: (N, 3) in the camera's optical frame, mm.

    The stripe's centres ``pixels`` (N, 2), distorted px, become rays (``camera.rays``) that
    meet the board's z = 0 plane, placed by ``T_cam_board``. Rays within 5° of that plane or
    meeting it behind the camera are dropped; with ``board`` given, so are points outside its
    printed pattern (:func:`board_extent_mm`), where the stripe runs on onto the table or
    stand.
    """
    points = points_on_plane(pixels, camera, Plane.z0_of(T_cam_board), _MIN_GRAZING_DEG)
    points = points[np.isfinite(points[:, 0])]
    if board is not None:
        x_min, x_max, y_min, y_max = board_extent_mm(board)
        local = transform_points(np.linalg.inv(T_cam_board), points)
        inside = (
            (local[:, 0] >= x_min)
            & (local[:, 0] <= x_max)
            & (local[:, 1] >= y_min)
            & (local[:, 1] <= y_max)
        )
        points = points[inside]
    return points


def _least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The total-least-squares plane of (N >= 3, 3) points: unit normal, offset >= 0 (mm)."""
    centroid = points.mean(axis=0)
    # The right singular vector of the smallest singular value is the direction of least spread.
    normal = np.linalg.svd(points - centroid, full_matrices=False)[2][-1]
    offset = float(normal @ centroid)
    if offset < 0.0:
        normal, offset = -normal, -offset
    return normal, offset


def fit_plane(
    points: np.ndarray, *, threshold_mm: float = 0.5, iterations: int = 500, seed: int = 0
) -> tuple[np.ndarray, float, np.ndarray]:
    """A plane {x : normal · x = offset} through points (N, 3), mm, robust to outliers.

    RANSAC: ``iterations`` planes through three points drawn by ``numpy.random.default_rng
    (seed)``, the one with most points within ``threshold_mm`` kept; then the least-squares
    (SVD) plane of those inliers, and again of the inliers of that plane, which counts the
    points the three-point plane's tilt had left out. Returns the unit normal, the offset (mm,
    >= 0) and the (N,) bool inlier mask. ValueError for fewer than three points.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {points.shape}")
    if len(points) < 3:
        raise ValueError(f"points: expected at least 3 points, got {len(points)}")
    rng = np.random.default_rng(seed)
    samples = np.array([rng.choice(len(points), 3, replace=False) for _ in range(iterations)])
    a, b, c = points[samples[:, 0]], points[samples[:, 1]], points[samples[:, 2]]
    normals = np.cross(b - a, c - a)
    lengths = np.linalg.norm(normals, axis=1)
    proper = lengths > 0.0  # three collinear points span no plane
    if not proper.any():
        raise ValueError("points: all collinear, no plane through them")
    normals = normals[proper] / lengths[proper, None]
    offsets = np.einsum("ij,ij->i", normals, a[proper])
    # All (N, iterations) distances at once: 10,000 points × 500 planes is 40 MB.
    counts = (np.abs(points @ normals.T - offsets) <= threshold_mm).sum(axis=0)
    best = int(np.argmax(counts))
    # The best sample's own three points are among its inliers, so the first fit has three.
    inliers = np.abs(points @ normals[best] - offsets[best]) <= threshold_mm
    for _ in range(2):
        if inliers.sum() < 3:
            raise ValueError(f"points: fewer than 3 within {threshold_mm} mm of the plane")
        normal, offset = _least_squares_plane(points[inliers])
        inliers = np.abs(points @ normal - offset) <= threshold_mm
    return normal, offset, inliers


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """The angle between two unit directions, 0..90° (a plane's normal has no sign)."""
    return math.degrees(math.acos(min(1.0, abs(float(u @ v)))))


def _angle_spread_deg(normals: list[np.ndarray]) -> float:
    return max((_angle_deg(u, v) for u, v in itertools.combinations(normals, 2)), default=0.0)


def calibrate_laser_plane(
    laser_id: int,
    views: list[PlaneView],
    *,
    board: BoardLike | None = None,
    threshold_mm: float = PLANE_THRESHOLD_MM,
    iterations: int = 500,
    seed: int = 0,
    min_angle_spread_deg: float = MIN_ANGLE_SPREAD_DEG,
) -> LaserPlaneResult:
    """Laser ``laser_id``'s plane in the sensor frame from its frames in ``views``.

    Every view's stripe points on the board (:func:`stripe_points_on_board`, ``board`` for the
    extent check) go to the sensor frame and are fitted together (:func:`fit_plane` with
    ``threshold_mm``, ``iterations``, ``seed``); each camera's points are also fitted alone,
    for the disagreement. ValueError when the views' board normals span less than
    ``min_angle_spread_deg`` (the laser plane is then not determined), or too few points.
    """
    clouds: list[np.ndarray] = []
    cameras: list[int] = []
    names: list[str] = []
    board_normals: list[np.ndarray] = []
    for view in views:
        points = stripe_points_on_board(view.pixels, view.camera, view.T_cam_board, board=board)
        if len(points) == 0:
            continue
        T_sensor_board = view.T_sensor_cam @ view.T_cam_board
        board_normals.append(T_sensor_board[:3, 2])
        clouds.append(transform_points(view.T_sensor_cam, points))
        cameras.extend([view.camera_index] * len(points))
        names.append(view.name)
    spread = _angle_spread_deg(board_normals)
    if spread < min_angle_spread_deg:
        raise ValueError(
            f"laser {laser_id}: the board normals of the {len(names)} views with stripe points "
            f"span {spread:.2f}°, expected at least {min_angle_spread_deg}°: tilt the board "
            "differently between views"
        )
    points = np.concatenate(clouds)
    camera_of = np.array(cameras)
    normal, offset, inliers = fit_plane(
        points, threshold_mm=threshold_mm, iterations=iterations, seed=seed
    )
    residual = float(np.sqrt(np.mean((points[inliers] @ normal - offset) ** 2)))

    disagreement_deg = disagreement_mm = None
    indices, counts = np.unique(camera_of, return_counts=True)
    if len(indices) == 2 and counts.min() >= 3:
        centroid = points[inliers].mean(axis=0)
        planes = [
            fit_plane(
                points[camera_of == k], threshold_mm=threshold_mm, iterations=iterations, seed=seed
            )[:2]
            for k in indices
        ]
        (n_a, d_a), (n_b, d_b) = planes
        disagreement_deg = _angle_deg(n_a, n_b)
        # Signed alike, each plane's signed distance of the centroid; their difference is how
        # far apart the two planes are there.
        sign = 1.0 if n_a @ n_b >= 0.0 else -1.0
        disagreement_mm = abs(float(centroid @ n_a - d_a) - sign * float(centroid @ n_b - d_b))

    return LaserPlaneResult(
        plane=LaserPlane(laser_id, normal, offset),
        residual_mm=residual,
        inliers=int(inliers.sum()),
        points=len(points),
        board_angle_spread_deg=spread,
        camera_disagreement_deg=disagreement_deg,
        camera_disagreement_mm=disagreement_mm,
        views=tuple(names),
    )
