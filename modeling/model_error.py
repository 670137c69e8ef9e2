"""How far the input points lie from their GNG model, three ways, each as mean ± standard
deviation (population, ddof 0) in mm, and how much of them the model covers:

- the paper's measure, as the paper defines it: the distance from each point to its related
  polygon patch, the triangles at the point's nearest node — exactly, to the nearest point of
  those triangles (not of their infinite planes, which would never exceed the quantisation
  error and would hide a hole); a point whose nearest node has no triangle falls back to the
  distance to that node, and those points are counted;
- the strict measure: the distance from each point to the closest point of the whole
  model's triangle mesh, never more than the paper's measure;
- the quantisation error: the distance from each point to its nearest node;
- coverage: the share of the points within ``covered_mm`` (one voxel) of the mesh.

Points, nodes and results are in mm in one frame, whichever the model was built in.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class ModelError:
    """The three measures (mm), how many points had no patch at their nearest node, and the
    share of points within ``covered_mm`` of the mesh.

    The strict measure is NaN, and the coverage 0, when the model has no triangles.
    """

    paper_mean_mm: float
    paper_std_mm: float
    strict_mean_mm: float
    strict_std_mm: float
    quantisation_mean_mm: float
    quantisation_std_mm: float
    points_without_patch: int
    coverage: float
    covered_mm: float

    def as_dict(self) -> dict[str, float | int | None]:
        """Plain floats and an int, e.g. for a YAML report; None for an undefined (NaN)
        measure, so that two reports of the same model compare equal."""
        return {k: None if v != v else v for k, v in asdict(self).items()}


def modelling_error(
    points_mm: np.ndarray,
    nodes_mm: np.ndarray,
    triangles: np.ndarray,
    node_of_point: np.ndarray | None = None,
    *,
    covered_mm: float = 10.0,
) -> ModelError:
    """The modelling error of the (N, 3) points against the model of ``nodes_mm`` (K, 3) and
    ``triangles`` (T, 3) node indices. ``node_of_point`` (N,) is each point's nearest node,
    found here when None; ``covered_mm`` the distance from the mesh within which a point
    counts as covered (one voxel)."""
    points, nodes, triangles = _checked(points_mm, nodes_mm, triangles)
    if node_of_point is None:
        _, node_of_point = cKDTree(nodes).query(points)
    node = _checked_nodes(node_of_point, len(points), len(nodes))
    quantisation = np.linalg.norm(points - nodes[node], axis=1)
    patch = patch_distances_mm(points, nodes, triangles, node)
    without = np.isnan(patch)
    paper = np.where(without, quantisation, patch)
    strict = mesh_distances_mm(points, nodes, triangles)
    return ModelError(
        paper_mean_mm=float(paper.mean()),
        paper_std_mm=float(paper.std()),
        strict_mean_mm=float(strict.mean()),
        strict_std_mm=float(strict.std()),
        quantisation_mean_mm=float(quantisation.mean()),
        quantisation_std_mm=float(quantisation.std()),
        points_without_patch=int(without.sum()),
        coverage=float(np.mean(strict <= covered_mm)),  # NaN compares False: no mesh, none
        covered_mm=float(covered_mm),
    )


def patch_distances_mm(
    points_mm: np.ndarray, nodes_mm: np.ndarray, triangles: np.ndarray, node_of_point: np.ndarray
) -> np.ndarray:
    """For each of the (N, 3) points, the distance (mm) to the nearest point of the triangles
    that have the point's node ``node_of_point`` (N,) as a corner: (N,), NaN where there is
    none."""
    points, nodes, triangles = _checked(points_mm, nodes_mm, triangles)
    node = _checked_nodes(node_of_point, len(points), len(nodes))
    corners = nodes[triangles]
    # The triangles at each node, and the points of each node, as runs of sorted indices.
    corner_node = triangles.ravel()
    by_node = np.argsort(corner_node, kind="stable")
    triangle_of_corner = by_node // 3
    corner_start = np.searchsorted(corner_node[by_node], np.arange(len(nodes) + 1))
    point_order = np.argsort(node, kind="stable")
    point_start = np.searchsorted(node[point_order], np.arange(len(nodes) + 1))
    distance = np.full(len(points), np.nan)
    for k in np.flatnonzero((np.diff(corner_start) > 0) & (np.diff(point_start) > 0)).tolist():
        at = corners[triangle_of_corner[corner_start[k] : corner_start[k + 1]]]
        mine = point_order[point_start[k] : point_start[k + 1]]
        distance[mine] = point_triangle_distances_mm(points[mine], at).min(axis=1)
    return distance


def point_triangle_distances_mm(points_mm: np.ndarray, corners_mm: np.ndarray) -> np.ndarray:
    """Distances (mm) from each of the (M, 3) points to the nearest point of each triangle of
    ``corners_mm`` (T, 3 corners, 3): (M, T). The nearest point is the point's projection on
    the triangle's plane when that falls inside the triangle, else on one of its edges; a
    triangle of zero area is its edges."""
    p = np.asarray(points_mm, dtype=np.float64)[:, None, :]  # (M, 1, 3)
    a, b, c = (np.asarray(corners_mm, dtype=np.float64)[None, :, i] for i in range(3))
    normal = np.cross(b - a, c - a)  # (1, T, 3)
    area2 = _dot(normal, normal)
    with np.errstate(invalid="ignore", divide="ignore"):
        height = _dot(p - a, normal) / area2  # along the unnormalised normal
        foot = p - height[..., None] * normal
        inside = area2 > 0
        for start, end in ((a, b), (b, c), (c, a)):
            inside = inside & (_dot(np.cross(end - start, foot - start), normal) >= 0)
        plane = np.abs(height) * np.sqrt(area2)
    edges = np.minimum.reduce([_segment_distances(p, s, e) for s, e in ((a, b), (b, c), (c, a))])
    return np.where(inside, plane, edges)


def _segment_distances(p: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distances from points ``p`` (M, 1, 3) to segments ``start``–``end`` (1, T, 3): (M, T)."""
    along = end - start
    length2 = _dot(along, along)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(_dot(p - start, along) / length2, 0.0, 1.0)
    t = np.where(length2 > 0, t, 0.0)
    return np.linalg.norm(p - (start + t[..., None] * along), axis=-1)


def mesh_distances_mm(
    points_mm: np.ndarray, nodes_mm: np.ndarray, triangles: np.ndarray
) -> np.ndarray:
    """For each of the (N, 3) points, the distance (mm) to the closest point of the triangle
    mesh of ``nodes_mm`` and ``triangles``: (N,), NaN everywhere if there is no triangle.

    Open3D's ray-casting scene works in float32; coordinates are taken relative to the nodes'
    centroid first, so that a model far from the frame's origin keeps its resolution.
    """
    points, nodes, triangles = _checked(points_mm, nodes_mm, triangles)
    if len(triangles) == 0:
        return np.full(len(points), np.nan)
    origin = nodes.mean(axis=0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor((nodes - origin).astype(np.float32)),
        o3d.core.Tensor(triangles.astype(np.uint32)),
    )
    query = o3d.core.Tensor((points - origin).astype(np.float32))
    return scene.compute_distance(query).numpy().astype(np.float64)


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Dot products along the last axis, broadcasting the others."""
    return np.sum(u * v, axis=-1)


def _checked(
    points_mm: np.ndarray, nodes_mm: np.ndarray, triangles: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    points = np.asarray(points_mm, dtype=np.float64)
    nodes = np.asarray(nodes_mm, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points_mm: expected (N, 3) with N ≥ 1, got shape {points.shape}")
    if nodes.ndim != 2 or nodes.shape[1] != 3 or len(nodes) == 0:
        raise ValueError(f"nodes_mm: expected (K, 3) with K ≥ 1, got shape {nodes.shape}")
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(nodes)):
        raise ValueError(f"triangles: expected node indices 0 … {len(nodes) - 1}")
    return points, nodes, triangles


def _checked_nodes(node_of_point: np.ndarray, n_points: int, n_nodes: int) -> np.ndarray:
    node = np.asarray(node_of_point)
    if (
        node.shape != (n_points,)
        or not np.issubdtype(node.dtype, np.integer)
        or node.min() < 0
        or node.max() >= n_nodes
    ):
        raise ValueError(f"node_of_point: expected ({n_points},) node indices 0 … {n_nodes - 1}")
    return node.astype(np.int64)
