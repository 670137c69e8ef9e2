"""The GNG model's polygon patches as PLY triangle meshes: one for the whole model, with each
vertex's obstacle as a field, and one per obstacle.

Files are ``format binary_little_endian 1.0`` with ``float`` x, y, z in mm (the model's frame),
``float`` nx, ny, nz (the unit vertex normal of the outward-wound triangles, zero for a node in
none), ``uchar`` red, green, blue (a colour per obstacle, grey for a node left out), one
``int`` field per vertex, faces as ``list uchar int vertex_indices`` and the GNG's graph as an
``edge`` element of ``int`` vertex1, vertex2. Open3D reads them — positions, normals, colours
and triangles with ``o3d.io.read_triangle_mesh``, the field with ``o3d.t.io.read_point_cloud``
(see :func:`triangulation.ply.read_ply_fields`) — but cannot write them: Open3D 0.20 writes a
tensor TriangleMesh through its legacy mesh, which drops every custom vertex attribute and the
edges, so they are written here with numpy.

As with the point files, a file is written whole or not at all
(``stripescan.utils.atomic_files``), so a crash never leaves half a mesh under the final name.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from stripescan.modeling.mesh_orientation import vertex_normals
from stripescan.utils.atomic_files import write_bytes_atomic

_INT32 = np.iinfo(np.int32)
# Obstacle colours (sRGB), by cluster number modulo their count: matplotlib's "tab10".
PALETTE = np.array(
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
     [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]],
    dtype=np.uint8,
)  # fmt: skip
LEFT_OUT = np.array([200, 200, 200], dtype=np.uint8)  # a node of no obstacle: light grey


def cluster_colours(cluster: np.ndarray) -> np.ndarray:
    """(K, 3) uint8 sRGB colour of each node's obstacle ``cluster`` (K,), -1 light grey."""
    cluster = np.asarray(cluster, dtype=np.int64)
    return np.where((cluster >= 0)[:, None], PALETTE[cluster % len(PALETTE)], LEFT_OUT)


def write_model_mesh(
    path: str | os.PathLike,
    nodes_mm: np.ndarray,
    triangles: np.ndarray,
    cluster: np.ndarray,
    edges: np.ndarray,
) -> None:
    """Write the whole model to the PLY ``path``: vertex i is node i of ``nodes_mm`` (K, 3)
    mm, with the field ``cluster`` from ``cluster`` (K,) (-1 for a node left out), the faces
    are ``triangles`` (T, 3) and the edges ``edges`` (E, 2) node indices."""
    path = Path(path)
    nodes, triangles, cluster = _checked(path, nodes_mm, triangles, cluster)
    edges = _checked_edges(path, edges, len(nodes))
    colours = cluster_colours(cluster)
    _write_mesh(path, nodes, triangles, edges, colours, "cluster", cluster)


def write_obstacle_meshes(
    folder: str | os.PathLike,
    nodes_mm: np.ndarray,
    triangles: np.ndarray,
    cluster: np.ndarray,
    edges: np.ndarray,
    prefix: str = "obstacle",
) -> list[Path]:
    """Write each obstacle's patches to ``folder``/``{prefix}-{c:03d}.ply`` for the clusters
    c = 0 … max of ``cluster`` (K,); return the paths in cluster order.

    An obstacle's vertices are its nodes of ``nodes_mm`` (K, 3) mm in node order, with the
    field ``node``, each one's index into ``nodes_mm``; its faces are the ``triangles``
    (T, 3) whose corners are its nodes, its edges those of ``edges`` (E, 2) between two of its
    nodes. An obstacle without patches gets vertices and edges only.
    Files of other obstacle numbers already in the folder are left alone.
    """
    folder = Path(folder)
    nodes, triangles, cluster = _checked(folder, nodes_mm, triangles, cluster)
    edges = _checked_edges(folder, edges, len(nodes))
    colours = cluster_colours(cluster)
    corner_cluster = cluster[triangles]
    if np.any(corner_cluster != corner_cluster[:, :1]) or np.any(corner_cluster < 0):
        raise ValueError(f"{folder}: every triangle's corners must be nodes of one cluster")
    paths = []
    for c in range(int(cluster.max()) + 1):
        mine = np.flatnonzero(cluster == c)
        renumber = np.full(len(nodes), -1, dtype=np.int64)
        renumber[mine] = np.arange(len(mine))
        path = folder / f"{prefix}-{c:03d}.ply"
        faces = renumber[triangles[corner_cluster[:, 0] == c]]
        links = renumber[edges[np.all(cluster[edges] == c, axis=1)]]
        _write_mesh(path, nodes[mine], faces, links, colours[mine], "node", mine)
        paths.append(path)
    return paths


def _checked(
    path: Path, nodes_mm: np.ndarray, triangles: np.ndarray, cluster: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nodes = np.asarray(nodes_mm, dtype=np.float64)
    if nodes.ndim != 2 or nodes.shape[1] != 3 or len(nodes) == 0:
        raise ValueError(f"{path}: nodes must be (K, 3) with K ≥ 1, got shape {nodes.shape}")
    triangles = np.asarray(triangles).reshape(-1, 3)
    if not np.issubdtype(triangles.dtype, np.integer) and len(triangles):
        raise ValueError(f"{path}: triangles must be node indices, got dtype {triangles.dtype}")
    triangles = triangles.astype(np.int64)
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(nodes)):
        raise ValueError(f"{path}: triangles must be node indices 0 … {len(nodes) - 1}")
    cluster = np.asarray(cluster)
    if cluster.shape != (len(nodes),) or not np.issubdtype(cluster.dtype, np.integer):
        raise ValueError(f"{path}: cluster must be ({len(nodes)},) integers")
    if cluster.min() < -1 or cluster.max() > _INT32.max:
        raise ValueError(f"{path}: clusters must be -1 (left out) or 0 … {_INT32.max}")
    return nodes, triangles, cluster.astype(np.int64)


def _checked_edges(path: Path, edges: np.ndarray, n_nodes: int) -> np.ndarray:
    edges = np.asarray(edges).reshape(-1, 2)
    if len(edges) and (
        not np.issubdtype(edges.dtype, np.integer) or edges.min() < 0 or edges.max() >= n_nodes
    ):
        raise ValueError(f"{path}: edges must be node index pairs 0 … {n_nodes - 1}")
    return edges.astype(np.int64)


def _write_mesh(
    path: Path,
    vertices_mm: np.ndarray,
    faces: np.ndarray,
    edges: np.ndarray,
    colours: np.ndarray,
    field: str,
    values: np.ndarray,
) -> None:
    """Write ``vertices_mm`` (V, 3) with their normals, ``colours`` (V, 3) uint8 and the
    int32 ``field`` ``values`` (V,), ``faces`` (F, 3) and ``edges`` (E, 2) to the PLY
    ``path``, whole or not at all."""
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: no folder {path.parent} to write into")
    vertex = np.empty(
        len(vertices_mm),
        dtype=[("xyz", "<f4", (3,)), ("normal", "<f4", (3,)), ("rgb", "u1", (3,)),
               (field, "<i4")],
    )  # fmt: skip
    vertex["xyz"] = vertices_mm
    vertex["normal"] = vertex_normals(vertices_mm, faces)
    vertex["rgb"] = colours
    vertex[field] = values
    face = np.empty(len(faces), dtype=[("count", "u1"), ("corners", "<i4", (3,))])
    face["count"] = 3
    face["corners"] = faces
    edge = np.asarray(edges, dtype="<i4").reshape(-1, 2)
    header = "\n".join(
        [
            "ply",
            "format binary_little_endian 1.0",
            "comment stripescan GNG obstacle model, mm",
            f"element vertex {len(vertex)}",
            "property float x",
            "property float y",
            "property float z",
            "property float nx",
            "property float ny",
            "property float nz",
            "property uchar red",
            "property uchar green",
            "property uchar blue",
            f"property int {field}",
            f"element face {len(face)}",
            "property list uchar int vertex_indices",
            f"element edge {len(edge)}",
            "property int vertex1",
            "property int vertex2",
            "end_header\n",
        ]
    )
    body = vertex.tobytes() + face.tobytes() + edge.tobytes()
    write_bytes_atomic(path, header.encode("ascii") + body)
