"""The GNG's edges as the paper's objects: each edge tested against the space it spans.

GNG links the two nodes nearest each signal, so where two obstacles stand closer than the
nodes' spacing (62 mm apart on the Fig. 10 fixture, against about 100 mm long edges at 50
nodes) an edge spans the empty space between them; and where a surface's data thins to a
seam (the PCL mug's handle at 200 nodes), edge ageing can cut one obstacle in two. The edges
are mended with evidence, in two steps:

1. **Cut across empty space.** An edge is cut when a point along it lies in a voxel a camera
   ray crossed (:class:`RayCrossings`), farther than ``clearance_mm``
   from every measured point (CAD's included). The clearance matters: rays graze a surface
   through the voxels it passes, and a chord between two nodes on a curved or poorly sampled
   face runs through such voxels. Measured points of the CAD count, because an obstacle's
   face next to a CAD plate is subtracted with the plate and is still a surface. The price:
   an edge that runs within the clearance of a measured surface — just above the floor, along
   a plate — is never cut, whatever it joins.
2. **Join across seams.** Two components are joined where a node of each lies within
   :data:`JOIN_FACTOR` times the longer of their mean edge lengths, by an edge that step 1
   would not cut.

Without free-space evidence (a cloud of unknown viewpoint) the edges stay as GNG left them:
neither step can tell empty space from space unseen. Positions in mm, one frame throughout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

JOIN_FACTOR = 1.5
"""Nodes of two components this many mean edge lengths apart (the longer of the two nodes')
are candidates for a join. Measured on the Fig. 10 session and the PCL mug and milk carton,
8 seeds at each of 50…250 nodes, at a clearance of 1.5 voxels: 1.5 keeps the two Fig. 10
obstacles apart in 40 of 40 models and the mug and the carton whole in 40 of 40 each; at 1.0
the mug's handle stays apart in 2 of 40 (its seam: 7.6 mm between nodes whose edges average
6.6 mm, at 200 nodes); at 2.0 joins across the Fig. 10 gap survive in 11 of 40."""


class RayCrossings(Protocol):
    """Where camera rays crossed empty space on a lattice of ``voxel_mm`` voxels
    (:class:`triangulation.free_space.FreeSpace`, which this layer does not import)."""

    @property
    def voxel_mm(self) -> float: ...

    def misses_at(self, points_mm: np.ndarray) -> np.ndarray:
        """(N,) the rays that crossed the voxel of each point (N, 3) mm, 0 where none did."""
        ...


@dataclass(frozen=True, eq=False)
class SpaceEvidence:
    """What an edge is tested against: the voxels camera rays crossed (``free_space``), a tree
    of every measured point (``measured``, CAD's included) and ``clearance_mm``."""

    free_space: RayCrossings
    measured: cKDTree
    clearance_mm: float

    @classmethod
    def of(
        cls, free_space: RayCrossings, measured_mm: np.ndarray, clearance_mm: float
    ) -> SpaceEvidence:
        """The evidence of ``free_space`` among the measured points (M, 3), mm."""
        return cls(free_space, cKDTree(np.asarray(measured_mm, dtype=np.float64)), clearance_mm)

    def empty_at(self, samples_mm: np.ndarray) -> np.ndarray:
        """(S,) bool: which points (S, 3) lie in empty space — in a voxel some ray crossed,
        farther than the clearance from every measured point."""
        crossed = self.free_space.misses_at(samples_mm) > 0
        distance, _ = self.measured.query(
            samples_mm[crossed], distance_upper_bound=self.clearance_mm
        )
        empty = np.zeros(len(samples_mm), dtype=bool)
        empty[crossed] = ~np.isfinite(distance)
        return empty


def edges_across_free_space(
    nodes_mm: np.ndarray, edges: np.ndarray, evidence: SpaceEvidence
) -> np.ndarray:
    """(E,) bool: which ``edges`` (E, 2) between ``nodes_mm`` (K, 3) pass through empty space
    (:meth:`SpaceEvidence.empty_at`), tried at points a quarter voxel apart, ends included."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) == 0:
        return np.zeros(0, dtype=bool)
    start = nodes_mm[edges[:, 0]]
    span = nodes_mm[edges[:, 1]] - start
    length = np.linalg.norm(span, axis=1)
    step = evidence.free_space.voxel_mm / 4
    count = np.ceil(length / step).astype(np.int64) + 1
    edge = np.repeat(np.arange(len(edges)), count)
    first = np.cumsum(count) - count
    t = (np.arange(len(edge)) - first[edge]) / np.maximum(count[edge] - 1, 1)
    empty = evidence.empty_at(start[edge] + t[:, None] * span[edge])
    return np.bincount(edge, weights=empty, minlength=len(edges)) > 0


def object_edges(
    nodes_mm: np.ndarray, edges: np.ndarray, winners: np.ndarray, evidence: SpaceEvidence
) -> np.ndarray:
    """The edges (E', 2, rows sorted) of GNG ``edges`` (E, 2) among ``nodes_mm`` (K, 3) whose
    components are the objects: those between ``winners`` (K,) bool (the nodes that are some
    point's nearest) not cut across empty space, and the joins across seams (module
    docstring)."""
    nodes = np.asarray(nodes_mm, dtype=np.float64)
    edges = np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1)
    edges = edges[winners[edges[:, 0]] & winners[edges[:, 1]]]
    edges = edges[~edges_across_free_space(nodes, edges, evidence)]
    joins = _seam_candidates(nodes, edges, winners)
    joins = joins[~edges_across_free_space(nodes, joins, evidence)]
    return np.unique(np.vstack([edges, joins]), axis=0)


def _seam_candidates(nodes: np.ndarray, edges: np.ndarray, winners: np.ndarray) -> np.ndarray:
    """(C, 2) sorted pairs of winners in different components of ``edges`` within
    :data:`JOIN_FACTOR` times the longer of the two nodes' mean edge lengths (a node without
    edges counts the median edge)."""
    if len(edges) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    k = len(nodes)
    length = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
    degree = np.bincount(edges.ravel(), minlength=k)
    total = np.bincount(edges.ravel(), weights=np.repeat(length, 2), minlength=k)
    mean = np.where(degree > 0, total / np.maximum(degree, 1), np.median(length))
    adjacency = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(k, k))
    _, component = connected_components(adjacency, directed=False)
    kept = np.flatnonzero(winners)
    pairs = cKDTree(nodes[kept]).query_pairs(JOIN_FACTOR * mean[kept].max(), output_type="ndarray")
    a, b = kept[pairs[:, 0]], kept[pairs[:, 1]]
    apart = np.linalg.norm(nodes[a] - nodes[b], axis=1)
    near = apart <= JOIN_FACTOR * np.maximum(mean[a], mean[b])
    chosen = near & (component[a] != component[b])
    return np.sort(np.stack([a[chosen], b[chosen]], axis=1), axis=1)
