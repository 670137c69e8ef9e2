"""A grown GNG graph as obstacles and polygon patches: its connected components are the
obstacles, its triangles (three nodes joined pairwise) the patches of their surfaces."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True, eq=False)
class GraphModel:
    """Clusters and patches of a GNG graph over K nodes.

    ``cluster`` (K,) int: the obstacle each node belongs to, 0 … n_clusters-1 numbered by
    each cluster's lowest node, -1 for nodes left out (see :func:`model_graph`);
    ``triangles`` (T, 3) int node indices, each row sorted, rows sorted.
    """

    cluster: np.ndarray
    n_clusters: int
    triangles: np.ndarray


def model_graph(n_nodes: int, edges: np.ndarray, keep: np.ndarray | None = None) -> GraphModel:
    """Clusters and triangles of the graph with ``n_nodes`` nodes and ``edges`` (E, 2).

    ``keep`` (K,) bool selects the nodes to model, e.g. those that win at least one input
    point: plain GNG can strand a few nodes between far clusters, edges ageing only from a
    winner, and those describe no surface. Edges touching a left-out node are ignored.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    keep = np.ones(n_nodes, dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    if keep.shape != (n_nodes,):
        raise ValueError(f"keep: expected shape ({n_nodes},), got {keep.shape}")
    if len(edges) and (edges.min() < 0 or edges.max() >= n_nodes):
        raise ValueError(f"edges: expected node indices 0 … {n_nodes - 1}")
    edges = edges[keep[edges[:, 0]] & keep[edges[:, 1]]]
    edges = np.sort(edges, axis=1)
    adjacency = coo_matrix(
        (np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes)
    ).tocsr()
    _, labels = connected_components(adjacency, directed=False)
    cluster = np.full(n_nodes, -1, dtype=np.int64)
    # Renumber the kept nodes' components by their lowest node, so numbering is deterministic.
    kept_labels = labels[keep]
    _, first = np.unique(kept_labels, return_index=True)
    order = np.argsort(first)
    renumber = np.empty(labels.max() + 1, dtype=np.int64)
    renumber[np.unique(kept_labels)[order]] = np.arange(len(order))
    cluster[keep] = renumber[kept_labels]
    return GraphModel(cluster, len(order), _triangles(adjacency))


def _triangles(upper: csr_matrix) -> np.ndarray:
    """Every triple i < j < k joined pairwise, from the upper-triangular adjacency (CSR)."""
    symmetric = (upper + upper.T).tocsr()
    found = []
    rows, cols = upper.nonzero()
    for i, j in zip(rows.tolist(), cols.tolist(), strict=True):
        neighbours_i = symmetric.indices[symmetric.indptr[i] : symmetric.indptr[i + 1]]
        neighbours_j = symmetric.indices[symmetric.indptr[j] : symmetric.indptr[j + 1]]
        for k in np.intersect1d(neighbours_i, neighbours_j):
            if k > j:
                found.append((i, j, int(k)))
    if not found:
        return np.empty((0, 3), dtype=np.int64)
    return np.array(sorted(found), dtype=np.int64)
