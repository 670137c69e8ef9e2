"""The patches' winding: consistent across shared edges, facing out of the obstacle."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from stripescan.modeling.mesh_orientation import oriented_triangles, vertex_normals


def _directed_edges_repeat(triangles: np.ndarray) -> int:
    """How many directed edges two triangles share: 0 when they are wound consistently."""
    directed = np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    _, counts = np.unique(directed, axis=0, return_counts=True)
    return int(np.sum(counts > 1))


def test_a_randomly_wound_sphere_is_wound_one_way_and_outward():
    mesh = o3d.geometry.TriangleMesh.create_icosahedron(radius=50.0).subdivide_loop(1)
    nodes = np.asarray(mesh.vertices) + [400.0, 300.0, 200.0]
    triangles = np.asarray(mesh.triangles).copy()
    flip = np.random.default_rng(0).random(len(triangles)) < 0.5
    triangles[flip] = triangles[flip][:, [0, 2, 1]]
    assert _directed_edges_repeat(triangles) > 0
    cluster = np.zeros(len(nodes), dtype=np.int64)
    wound = oriented_triangles(nodes, triangles, cluster, nodes, cluster)
    assert _directed_edges_repeat(wound) == 0
    assert np.array_equal(np.sort(wound, axis=1), np.sort(triangles, axis=1))  # same rows
    corners = nodes[wound]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    outward = np.einsum("ij,ij->i", normal, corners.mean(axis=1) - [400.0, 300.0, 200.0])
    assert np.all(outward > 0)
    radial = (nodes - [400.0, 300.0, 200.0]) / 50.0
    assert np.all(np.einsum("ij,ij->i", vertex_normals(nodes, wound), radial) > 0.95)


def test_each_obstacle_faces_out_of_its_own_points():
    """Two open patches, one each side of their obstacles' points: each faces away."""
    square = np.array([[0.0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]])
    nodes = np.vstack([square, square + [100.0, 0, 0]])
    triangles = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]])
    cluster = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    # Obstacle 0's points lie below its patch, obstacle 1's above its own.
    points = np.array([[5.0, 5, -20], [105, 5, 20]])
    wound = oriented_triangles(nodes, triangles, cluster, points, np.array([0, 1]))
    normals = vertex_normals(nodes, wound)
    np.testing.assert_allclose(normals[:4], [[0, 0, 1]] * 4)
    np.testing.assert_allclose(normals[4:], [[0, 0, -1]] * 4)
