"""Posture and size of an obstacle by fitting the primitive that explains its visible surface
best: a box, a cylinder or a plane, each found by RANSAC and refined by least squares.

Positions in mm, in the frame of the points (world, after CAD subtraction). A scan sees one
side of an obstacle, so every fit is of the visible surface: a box's faces (up to three, found
one by one by RANSAC plane segmentation (numpy, seeded: Open3D's segment_plane gives other
planes in another process for the same seed), refined by least squares on their inliers and
made orthogonal), a cylinder's side and cap (its axis the direction the side's normals are
perpendicular to, by RANSAC over pairs of normals, then the whole cylinder refined by
scipy.optimize.least_squares with a robust loss), or one plane. The residual of each is the RMS
distance of the points to its surface; the primitive of the smallest residual is the obstacle's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d
from scipy.optimize import least_squares

KINDS = ("box", "cylinder", "plane")
_NORMAL_NEIGHBOURS = 12  # points whose plane gives a point's normal
MIN_POINTS = 2 * _NORMAL_NEIGHBOURS  # fewer points fix no primitive
_PERPENDICULAR = 0.2  # |cos| below which a normal is taken as perpendicular to an axis
_PARALLEL = 0.98  # |cos| above which a normal is taken as parallel to it
_MIN_FACE_SHARE = 0.1  # of the points: a smaller plane is no face of a box
_TRIM_PERCENT = 0.5
_RANSAC_TRIALS = 1000  # planes tried per face, as many as Open3D's segment_plane was given
_RANSAC_CHUNK = 64  # trials scored at once: (points × 64) distances in memory


@dataclass(frozen=True, eq=False)
class Primitive:
    """A fitted solid: ``kind`` one of :data:`KINDS`; ``centre_mm`` (3,); ``axes`` (3, 3) its
    frame as unit rows, right-handed — a box's edges, a cylinder's axis as the third row, a
    plane's normal as the third; ``size_mm`` (3,) — a box's edge lengths along the axes, a
    cylinder's diameter, diameter and height, a plane's extents and 0; ``residual_mm`` the RMS
    distance of the points to its surface; ``yaw_deg`` the angle about world z of its first
    horizontal axis in [0, 90) for a box (a box's four yaws are one), [0, 180) otherwise."""

    kind: str
    centre_mm: np.ndarray
    axes: np.ndarray
    size_mm: np.ndarray
    residual_mm: float

    @property
    def radius_mm(self) -> float | None:
        """A cylinder's radius, None for the others."""
        return float(self.size_mm[0] / 2) if self.kind == "cylinder" else None

    @property
    def yaw_deg(self) -> float:
        horizontal = min(self.axes, key=lambda axis: abs(axis[2]))
        period = 90.0 if self.kind == "box" else 180.0
        return float(np.degrees(np.arctan2(horizontal[1], horizontal[0])) % period)

    def as_dict(self) -> dict[str, Any]:
        """Plain values, e.g. for a YAML report."""
        return {
            "kind": self.kind,
            "centre_mm": self.centre_mm.tolist(),
            "axes": self.axes.tolist(),
            "size_mm": self.size_mm.tolist(),
            "radius_mm": self.radius_mm,
            "yaw_deg": self.yaw_deg,
            "residual_mm": self.residual_mm,
        }


def fit_primitive(
    points_mm: np.ndarray, *, tolerance_mm: float = 10.0, seed: int = 0
) -> tuple[Primitive, dict[str, float]]:
    """The primitive that explains the (N, 3) points best, and every kind's residual (mm).

    ``tolerance_mm`` is the RANSAC inlier distance (one voxel); ``seed`` fixes RANSAC's draws.
    """
    points = np.asarray(points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < MIN_POINTS:
        raise ValueError(f"points_mm: expected (N, 3) with N ≥ {MIN_POINTS}")
    normals = _normals(points)
    rng = np.random.default_rng(seed)
    fits = [
        fit_box(points, tolerance_mm, seed),
        fit_cylinder(points, normals, tolerance_mm, rng),
        fit_plane(points, tolerance_mm, seed),
    ]
    fits = [fit for fit in fits if fit is not None]
    best = min(fits, key=lambda fit: fit.residual_mm)
    return best, {fit.kind: fit.residual_mm for fit in fits}


def fit_plane(points: np.ndarray, tolerance_mm: float, seed: int) -> Primitive:
    """One plane: RANSAC, then least squares on its inliers; extents along its in-plane
    principal directions."""
    normal, inliers = _ransac_plane(points, tolerance_mm, seed)
    centre = points[inliers].mean(axis=0)
    in_plane = points - centre
    in_plane -= np.outer(in_plane @ normal, normal)
    _, _, rows = np.linalg.svd(in_plane, full_matrices=False)
    axes = _right_handed(np.array([rows[0], np.cross(normal, rows[0]), normal]))
    local = (points - centre) @ axes.T
    low, high = local.min(axis=0), local.max(axis=0)
    centre = centre + ((low + high) / 2 * [1, 1, 0]) @ axes
    size = np.array([high[0] - low[0], high[1] - low[1], 0.0])
    return Primitive("plane", centre, axes, size, _rms(local[:, 2]))


def fit_box(points: np.ndarray, tolerance_mm: float, seed: int) -> Primitive | None:
    """A box from its visible faces: up to three planes found in turn by RANSAC (each refined
    by least squares on its inliers), made the nearest orthogonal frame; the box spans the
    points along each axis. None when no face holds a tenth of the points."""
    normals = []
    left = np.arange(len(points))
    while len(normals) < 3 and len(left) >= _MIN_FACE_SHARE * len(points):
        normal, inliers = _ransac_plane(points[left], tolerance_mm, seed + len(normals))
        if len(inliers) < _MIN_FACE_SHARE * len(points):
            break
        # A plane square to the faces found is another face; a parallel one the far side; one
        # at another angle (a carton's gable) no face of a box.
        if all(abs(normal @ found) < _PERPENDICULAR for found in normals):
            normals.append(normal)
        left = np.delete(left, inliers)
    if not normals:
        return None
    axes = _upright(_frame_of(np.array(normals), points))
    local = points @ axes.T
    # A stray voxel or two at an edge (a pixel that saw both the face and what lay behind it)
    # would stretch the box: it spans the points but the outermost half percent on each side.
    low, high = np.percentile(local, [_TRIM_PERCENT, 100 - _TRIM_PERCENT], axis=0)
    centre = ((low + high) / 2) @ axes
    size = high - low
    q = np.abs(local - (low + high) / 2) - size / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return Primitive("box", centre, axes, size, _rms(outside + inside))


def fit_cylinder(
    points: np.ndarray, normals: np.ndarray, tolerance_mm: float, rng: np.random.Generator
) -> Primitive | None:
    """A cylinder: its axis the direction that most normals are perpendicular to (its side) or
    parallel to (its cap), by RANSAC over single normals and the cross products of pairs, the
    circle of the side points through the points projected along it, then axis, centre,
    radius and length refined together by least squares on the distance to the finite
    cylinder's surface (a soft-L1 loss of scale ``tolerance_mm``). None when no axis has a
    tenth of the normals perpendicular to it."""
    best_axis, best_count = None, 0
    for draw in range(400):
        i, j = rng.choice(len(normals), size=2, replace=False)
        # Even draws: a cap's normal is the axis; odd: two side normals span the cross-section.
        axis = normals[i] if draw % 2 == 0 else np.cross(normals[i], normals[j])
        length = np.linalg.norm(axis)
        if length < 0.3:  # nearly parallel normals fix no axis
            continue
        axis = axis / length
        cos = np.abs(normals @ axis)
        perpendicular = int(np.sum(cos < _PERPENDICULAR))
        count = perpendicular + int(np.sum(cos > _PARALLEL))
        if count > best_count and perpendicular >= _MIN_FACE_SHARE * len(points):
            best_axis, best_count = axis, count
    if best_axis is None:
        return None
    side = np.abs(normals @ best_axis) < _PERPENDICULAR
    axes = _right_handed(_frame_around(best_axis))
    local = points @ axes.T
    centre_2d, radius = _circle(local[side, :2])
    along = local[:, 2]
    start = np.array(
        [0.0, 0.0, *centre_2d, radius, (along.min() + along.max()) / 2,
         along.max() - along.min()]
    )  # fmt: skip

    def residuals(x: np.ndarray) -> np.ndarray:
        frame = _tilted(axes, x[0], x[1])
        q = points @ frame.T - [x[2], x[3], x[5]]
        return _cylinder_distance(q, x[4], x[6])

    x = least_squares(residuals, start, loss="soft_l1", f_scale=tolerance_mm).x
    # An end that is not seen does not hold the length: it ends where the points do.
    frame = _tilted(axes, x[0], x[1])
    along = points @ frame[2]
    low = max(x[5] - abs(x[6]) / 2, along.min())
    high = min(x[5] + abs(x[6]) / 2, along.max())
    x[5], x[6] = (low + high) / 2, high - low
    centre = np.array([x[2], x[3], x[5]]) @ frame
    size = np.array([2 * abs(x[4]), 2 * abs(x[4]), x[6]])
    frame = _right_handed(frame)
    if frame[2, 2] < 0:  # the axis upward, as a standing cylinder's
        frame = np.array([frame[1], frame[0], -frame[2]])
    return Primitive("cylinder", centre, frame, size, _rms(residuals(x)))


def _cylinder_distance(q: np.ndarray, radius: float, length: float) -> np.ndarray:
    """Signed distances of points ``q`` (N, 3), in the cylinder's frame about its centre, to
    the surface of the finite cylinder of ``radius`` and ``length`` along z."""
    radial = np.hypot(q[:, 0], q[:, 1]) - abs(radius)
    axial = np.abs(q[:, 2]) - abs(length) / 2
    outside = np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0))
    return outside + np.minimum(np.maximum(radial, axial), 0.0)


def _normals(points: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals of the local planes of each point's nearest points (Open3D)."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(_NORMAL_NEIGHBOURS))
    return np.asarray(cloud.normals)


def _ransac_plane(
    points: np.ndarray, tolerance_mm: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """The unit normal of the plane with most points within ``tolerance_mm`` (RANSAC over
    :data:`_RANSAC_TRIALS` triples of points drawn from ``seed``; the first of equal counts)
    refined by least squares on those inliers, and the inliers' indices."""
    rng = np.random.default_rng(seed)
    triples = points[rng.integers(0, len(points), (_RANSAC_TRIALS, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    # A repeated or collinear triple spans no plane: its normal is zero and it holds no point.
    normals = np.divide(
        normals, norms[:, None], out=np.zeros_like(normals), where=norms[:, None] > 0
    )
    counts = np.zeros(_RANSAC_TRIALS, dtype=np.int64)
    for first in range(0, _RANSAC_TRIALS, _RANSAC_CHUNK):
        trials = slice(first, first + _RANSAC_CHUNK)
        offsets = np.einsum("kd,kd->k", normals[trials], triples[trials, 0])
        distance = np.abs(points @ normals[trials].T - offsets)
        counts[trials] = np.count_nonzero(distance <= tolerance_mm, axis=0)
    counts[norms == 0] = 0
    best = int(np.argmax(counts))
    distance = np.abs((points - triples[best, 0]) @ normals[best])
    inliers = np.flatnonzero(distance <= tolerance_mm)
    chosen = points[inliers]
    _, _, rows = np.linalg.svd(chosen - chosen.mean(axis=0), full_matrices=False)
    return rows[2], inliers


def _frame_of(normals: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The right-handed orthonormal frame (3, 3 rows) nearest to the face ``normals``: two or
    three by SVD (a missing third their cross product); one, with the points' principal
    direction across it."""
    if len(normals) == 1:
        return _right_handed(_frame_around(normals[0], points))
    if len(normals) == 2:
        normals = np.vstack([normals, np.cross(normals[0], normals[1])])
    u, _, vt = np.linalg.svd(normals)
    return _right_handed(u @ vt)


def _frame_around(axis: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
    """Rows x, y, ``axis``: x the points' principal direction across ``axis`` when given,
    else any direction across it."""
    axis = axis / np.linalg.norm(axis)
    if points is not None:
        across = points - points.mean(axis=0)
        across -= np.outer(across @ axis, axis)
        x = np.linalg.svd(across, full_matrices=False)[2][0]
    else:
        x = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    x = x - (x @ axis) * axis
    x /= np.linalg.norm(x)
    return np.array([x, np.cross(axis, x), axis])


def _tilted(axes: np.ndarray, a: float, b: float) -> np.ndarray:
    """``axes`` turned by small angles ``a`` about its x and ``b`` about its y (radians)."""
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    turn = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]]) @ np.array(
        [[1, 0, 0], [0, ca, -sa], [0, sa, ca]]
    )
    return turn.T @ axes


def _circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares circle (Kåsa's algebraic fit) through the (M, 2) points."""
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    b = np.sum(xy**2, axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([cx, cy]), float(np.sqrt(max(c + cx**2 + cy**2, 0.0)))


def _upright(axes: np.ndarray) -> np.ndarray:
    """The rows of a right-handed frame reordered so that the one nearest world z comes last,
    pointing up, and the frame stays right-handed: a standing box's height is its third side."""
    axes = axes[np.argsort(np.abs(axes[:, 2]), kind="stable")]
    if axes[2, 2] < 0:
        axes[2] = -axes[2]
    # Swapping the two horizontal rows restores the handedness the reordering may have lost.
    return axes if np.linalg.det(axes) > 0 else axes[[1, 0, 2]]


def _right_handed(axes: np.ndarray) -> np.ndarray:
    axes = np.array(axes, dtype=np.float64)
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
    return axes


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))
