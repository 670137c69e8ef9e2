"""The patches' winding: every triangle of an obstacle wound like its neighbours, and facing
out of the obstacle, so that its normals (right-hand rule, corner 0 → 1 → 2) point away from
the surface's inside, as a planner's or a renderer's back-face test expects.

Positions in mm in the model's frame. Open3D orients each connected patch (``orient_triangles``
walks the triangles across shared edges); which of the two windings is "out" is then chosen
per obstacle, where the obstacle's points (the visible surface seen by the sensor) lie behind
the patch on average.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d


def oriented_triangles(
    nodes_mm: np.ndarray, triangles: np.ndarray, cluster: np.ndarray, points_mm: np.ndarray,
    cluster_of_point: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """``triangles`` (T, 3) node indices of ``nodes_mm`` (K, 3) rewound: consistent across
    each connected patch (Open3D's orientation, where the patch is orientable) and, per
    obstacle of ``cluster`` (K,), with the normals pointing away from the centroid of its
    points (``points_mm`` (N, 3) with ``cluster_of_point`` (N,)). Rows keep their order."""
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) == 0:
        return triangles
    nodes = np.asarray(nodes_mm, dtype=np.float64)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(nodes), o3d.utility.Vector3iVector(triangles.astype(np.int32))
    )
    mesh.orient_triangles()  # False for a patch that cannot be oriented: left as it is
    wound = np.asarray(mesh.triangles, dtype=np.int64)
    corners = nodes[wound]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    of_triangle = np.asarray(cluster)[wound[:, 0]]
    for c in np.unique(of_triangle).tolist():
        mine = of_triangle == c
        inside = np.asarray(points_mm)[np.asarray(cluster_of_point) == c].mean(axis=0)
        outward = np.einsum("ij,ij->", normal[mine], corners[mine].mean(axis=1) - inside)
        if outward < 0:
            wound[mine] = wound[mine][:, [0, 2, 1]]
    return wound


def vertex_normals(nodes_mm: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(K, 3) unit normals of the nodes: the area-weighted mean of the normals of their
    triangles (as wound); zero for a node in no triangle."""
    nodes = np.asarray(nodes_mm, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    corners = nodes[triangles]
    # The cross product's length is twice the area: the sum weights by area.
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    total = np.zeros_like(nodes)
    for k in range(3):
        np.add.at(total, triangles[:, k], normal)
    length = np.linalg.norm(total, axis=1, keepdims=True)
    return np.divide(total, length, out=np.zeros_like(total), where=length > 0)
