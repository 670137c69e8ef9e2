"""Obstacles of a point set as the GNG graph's connected components (the paper's section 3.2):
what each one is and where it stands — point count, bounding box, centroid, the spread of its
points (principal axes and extent), and its posture and size as the primitive fitted to it
(box, cylinder or plane, :mod:`modeling.primitives`) — and :func:`model_obstacles`, the whole
modelling of one point set from GNG to modelling error.

All positions are in mm in the frame the points are given in (world, after CAD subtraction);
every input point belongs to the cluster of its nearest node.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from sklearn.metrics import adjusted_rand_score

from stripescan.modeling.gng import GrowingNeuralGas
from stripescan.modeling.graph_objects import SpaceEvidence, object_edges
from stripescan.modeling.mesh_orientation import oriented_triangles
from stripescan.modeling.model_error import ModelError, modelling_error
from stripescan.modeling.patches import complete_faces, model_graph
from stripescan.modeling.primitives import MIN_POINTS, Primitive, fit_primitive

FORGET_VOXELS = 2.0
"""A continued network's node this many voxels from every point describes nothing there now:
a node on a surface stands within about a voxel of its points (the mean of its signals)."""


@dataclass(frozen=True, eq=False)
class Obstacle:
    """One cluster's points, summarised.

    ``bbox_min_mm``, ``bbox_max_mm`` (3,): the axis-aligned bounding box; ``centroid_mm`` (3,)
    the mean point; ``axes`` (3, 3): the principal axes as unit rows, eigenvectors of the
    points' covariance by decreasing variance, each signed so that its largest component
    (the first of equal ones) is positive except the third, which is ``axes[0] × axes[1]`` so
    that the rows form a right-handed frame (the obstacle's posture). Axes of equal variance
    are not unique, e.g. for a cube's surface: then any orthonormal rows spanning them may come.
    ``extent_mm`` (3,): the spread of the points along each axis, max − min of their
    projections. These describe the visible points, not the solid: ``primitive`` is the
    box, cylinder or plane that explains them best, its posture and size the obstacle's (None
    for fewer points than fix one), and ``fit_residuals_mm`` every kind's RMS residual.
    """

    cluster: int
    n_points: int
    bbox_min_mm: np.ndarray
    bbox_max_mm: np.ndarray
    centroid_mm: np.ndarray
    axes: np.ndarray
    extent_mm: np.ndarray
    primitive: Primitive | None
    fit_residuals_mm: dict[str, float]

    def as_dict(self) -> dict[str, Any]:
        """Plain ints, floats and lists, e.g. for a YAML report."""
        return {
            "cluster": self.cluster,
            "n_points": self.n_points,
            "bbox_min_mm": self.bbox_min_mm.tolist(),
            "bbox_max_mm": self.bbox_max_mm.tolist(),
            "centroid_mm": self.centroid_mm.tolist(),
            "axes": self.axes.tolist(),
            "extent_mm": self.extent_mm.tolist(),
            "primitive": None if self.primitive is None else self.primitive.as_dict(),
            "fit_residuals_mm": dict(self.fit_residuals_mm),
        }


def describe_obstacles(
    points_mm: np.ndarray,
    node_of_point: np.ndarray,
    cluster_of_node: np.ndarray,
    *,
    tolerance_mm: float = 10.0,
) -> list[Obstacle]:
    """One :class:`Obstacle` per cluster that holds a point, in cluster order.

    ``points_mm`` (N, 3) mm; ``node_of_point`` (N,) the index of each point's nearest node;
    ``cluster_of_node`` (K,) each node's cluster as :func:`modeling.patches.model_graph`
    numbers them, -1 for nodes left out, whose points are left out too; ``tolerance_mm`` the
    primitives' RANSAC inlier distance (one voxel).
    """
    points = np.asarray(points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_mm: expected shape (N, 3), got {points.shape}")
    node = np.asarray(node_of_point)
    cluster_of_node = np.asarray(cluster_of_node)
    if node.shape != (len(points),) or not np.issubdtype(node.dtype, np.integer):
        raise ValueError(f"node_of_point: expected ({len(points)},) integers, got {node.shape}")
    if len(node) and (node.min() < 0 or node.max() >= len(cluster_of_node)):
        raise ValueError(f"node_of_point: expected node indices 0 … {len(cluster_of_node) - 1}")
    cluster_of_point = cluster_of_node[node]
    return [
        _describe(int(c), points[cluster_of_point == c], tolerance_mm)
        for c in np.unique(cluster_of_point[cluster_of_point >= 0]).tolist()
    ]


def _describe(cluster: int, points: np.ndarray, tolerance_mm: float) -> Obstacle:
    centroid = points.mean(axis=0)
    centred = points - centroid
    _, vectors = np.linalg.eigh(centred.T @ centred / len(points))  # ascending variance
    axes = vectors[:, ::-1].T.copy()
    for row in axes[:2]:
        row *= np.sign(row[np.argmax(np.abs(row))])
    axes[2] = np.cross(axes[0], axes[1])
    along = centred @ axes.T
    primitive, residuals = (
        fit_primitive(points, tolerance_mm=tolerance_mm, seed=cluster)
        if len(points) >= MIN_POINTS
        else (None, {})
    )
    return Obstacle(
        cluster=cluster,
        n_points=len(points),
        bbox_min_mm=points.min(axis=0),
        bbox_max_mm=points.max(axis=0),
        centroid_mm=centroid,
        axes=axes,
        extent_mm=along.max(axis=0) - along.min(axis=0),
        primitive=primitive,
        fit_residuals_mm=residuals,
    )


@dataclass(frozen=True)
class CrossCheck:
    """The objects against a clustering of the points themselves (joined within ``gap_mm``):
    how many clusters of at least the smallest obstacle's points there are, and the adjusted
    Rand index of the two labellings (1: the same partition; about 0: no better than chance),
    noise counted as a label of its own."""

    gap_mm: float
    point_clusters: int
    adjusted_rand_index: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "gap_mm": self.gap_mm,
            "point_clusters": self.point_clusters,
            "adjusted_rand_index": self.adjusted_rand_index,
        }


@dataclass(frozen=True, eq=False)
class ObstacleModel:
    """The GNG model of one point set, over the K nodes that win at least one point.

    ``nodes_mm`` (K, 3); ``edges`` (E, 2) node indices after
    :func:`modeling.patches.complete_faces` (rows sorted) and ``triangles`` (T, 3) wound
    consistently and outward (:mod:`modeling.mesh_orientation`); ``cluster`` (K,) each node's
    obstacle, 0 … len(obstacles) − 1; ``node_of_point`` (N,) and ``cluster_of_point`` (N,)
    each input point's nearest node and its obstacle; ``obstacles`` in cluster order;
    ``error`` the modelling error of the points against this model; ``cross_check`` the
    objects against a clustering of the points, when one was asked for.
    """

    nodes_mm: np.ndarray
    edges: np.ndarray
    triangles: np.ndarray
    cluster: np.ndarray
    node_of_point: np.ndarray
    cluster_of_point: np.ndarray
    obstacles: tuple[Obstacle, ...]
    error: ModelError
    cross_check: CrossCheck | None = None

    def as_dict(self) -> dict[str, Any]:
        """Counts, obstacles and errors as plain values, e.g. for a YAML report."""
        return {
            "n_nodes": len(self.nodes_mm),
            "n_edges": len(self.edges),
            "n_triangles": len(self.triangles),
            "obstacles": [obstacle.as_dict() for obstacle in self.obstacles],
            "error": self.error.as_dict(),
            "cross_check": None if self.cross_check is None else self.cross_check.as_dict(),
        }


def model_obstacles(
    points_mm: np.ndarray,
    n_nodes: int,
    *,
    density: np.ndarray | None = None,
    random_state: int | None = 0,
    gng_params: dict[str, Any] | None = None,
    evidence: SpaceEvidence | None = None,
    gap_mm: float | None = None,
    min_points: int = 1,
    covered_mm: float = 10.0,
    gng: GrowingNeuralGas | None = None,
) -> ObstacleModel:
    """Model the (N, 3) points (mm) with a GNG of at most ``n_nodes`` nodes, as the paper does.

    GNG is fitted with ``density`` (N,) as the probability of drawing each point (e.g.
    :func:`modeling.density.plane_fit_density`; uniform when None), ``random_state`` and
    any other :class:`~modeling.gng.GrowingNeuralGas` parameters in ``gng_params``. Only the
    nodes that are some point's nearest are kept (others describe no surface), the faces are
    completed, and the objects — the graph's connected components — the obstacles and the
    modelling error are read off.

    ``evidence``: the voxels camera rays crossed and every measured point, CAD's included;
    with it, edges across empty space are cut and seams joined (:mod:`modeling.graph_objects`).
    Without it the objects are the components edge ageing leaves.
    ``gap_mm``: the cross-check — the points joined within this distance are clustered, and
    the agreement of those clusters with the objects is reported (``cross_check``).
    ``min_points``: an object of fewer points is noise (an outlier voxel, say); its nodes get
    cluster -1 and it is no obstacle. ``covered_mm``: a point this near the mesh is covered
    (:class:`~modeling.model_error.ModelError`'s coverage; one voxel).

    ``gng``: a network to continue rather than fit anew (a model that grows as the points do;
    ``n_nodes``, ``random_state`` and ``gng_params`` are then its own): its nodes farther than
    :data:`FORGET_VOXELS` times ``covered_mm`` from every point are forgotten, and it is
    continued with ``partial_fit`` for its own ``n_signals``.
    """
    points = np.asarray(points_mm, dtype=np.float64)
    if gng is None:
        gng = GrowingNeuralGas(n_nodes, random_state=random_state, **(gng_params or {}))
        gng.fit(points, sample_weight=density)
    else:
        if hasattr(gng, "nodes_"):
            gng.forget(points, FORGET_VOXELS * covered_mm)
        gng.partial_fit(points, sample_weight=density)
    nearest = gng.nearest_node(points)
    winners = np.zeros(len(gng.nodes_), dtype=bool)
    winners[nearest] = True
    edges = gng.edges_
    if evidence is not None:
        edges = object_edges(gng.nodes_, edges, winners, evidence)
    edges, triangles = complete_faces(gng.nodes_, edges, winners)
    cluster = _without_small(
        model_graph(len(gng.nodes_), edges, winners).cluster, nearest, min_points
    )
    triangles = triangles[np.all(cluster[triangles] >= 0, axis=1)]
    # Renumber the winners 0 … K-1; the map is increasing, so sorted rows stay sorted.
    renumber = np.cumsum(winners) - 1
    node_of_point = renumber[nearest]
    nodes = gng.nodes_[winners]
    triangles = oriented_triangles(
        nodes, renumber[triangles], cluster[winners], points, cluster[nearest]
    )
    return ObstacleModel(
        nodes_mm=nodes,
        edges=renumber[edges],
        triangles=triangles,
        cluster=cluster[winners],
        node_of_point=node_of_point,
        cluster_of_point=cluster[nearest],
        obstacles=tuple(
            describe_obstacles(points, node_of_point, cluster[winners], tolerance_mm=covered_mm)
        ),
        error=modelling_error(points, nodes, triangles, node_of_point, covered_mm=covered_mm),
        cross_check=None
        if gap_mm is None
        else _cross_check(points, cluster[nearest], gap_mm, min_points),
    )


def _cross_check(
    points: np.ndarray, cluster_of_point: np.ndarray, gap_mm: float, min_points: int
) -> CrossCheck:
    """The points' clusters (joined within ``gap_mm``; fewer than ``min_points`` are noise)
    against the objects ``cluster_of_point`` (N,), -1 for noise."""
    pairs = cKDTree(points).query_pairs(gap_mm, output_type="ndarray")
    adjacency = coo_matrix(
        (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
        shape=(len(points), len(points)),
    )
    _, label = connected_components(adjacency, directed=False)
    sizes = np.bincount(label)
    label = np.where(sizes[label] >= min_points, label, -1)
    return CrossCheck(
        gap_mm=gap_mm,
        point_clusters=int(np.count_nonzero(sizes >= min_points)),
        adjusted_rand_index=float(adjusted_rand_score(label, cluster_of_point)),
    )


def _without_small(cluster: np.ndarray, nearest: np.ndarray, min_points: int) -> np.ndarray:
    """``cluster`` (K,) with the clusters that win fewer than ``min_points`` of the points
    (whose nearest nodes are ``nearest``) set to -1 and the rest renumbered 0, 1, … in order."""
    counts = np.bincount(cluster[nearest][cluster[nearest] >= 0], minlength=cluster.max() + 1)
    renumber = np.where(counts >= min_points, np.cumsum(counts >= min_points) - 1, -1)
    return np.where(cluster >= 0, renumber[np.maximum(cluster, 0)], -1)
