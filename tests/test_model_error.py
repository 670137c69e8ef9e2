"""The modelling error: the paper's patch distance, point-to-mesh, quantisation, coverage."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from stripescan.modeling.model_error import (
    mesh_distances_mm,
    modelling_error,
    patch_distances_mm,
    point_triangle_distances_mm,
)

# A slanted frame far from the origin (mm), so that nothing holds only because of the axes.
_ROTATION = Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix()
_SHIFT = np.array([1500.0, -800.0, 2300.0])


def _in_frame(local_mm: np.ndarray) -> np.ndarray:
    return local_mm @ _ROTATION.T + _SHIFT


def _triangulated_square(n: int = 6, spacing_mm: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """An n × n lattice in the local plane z = 0, each cell split in two: nodes, triangles."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    nodes = np.column_stack([i.ravel(), j.ravel(), np.zeros(n * n)]) * spacing_mm
    index = np.arange(n * n).reshape(n, n)
    a, b, c, d = index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]
    triangles = np.vstack(
        [np.column_stack([a.ravel(), b.ravel(), c.ravel()]),
         np.column_stack([a.ravel(), c.ravel(), d.ravel()])]
    )  # fmt: skip
    return nodes, triangles


def _points_on_square(n_points: int, side_mm: float, height_mm: float) -> np.ndarray:
    rng = np.random.default_rng(1)
    xy = rng.uniform(0.0, side_mm, (n_points, 2))
    return np.column_stack([xy, np.full(n_points, height_mm)])


def test_points_on_an_exactly_triangulated_plane_have_no_error():
    nodes, triangles = _triangulated_square()
    points = _points_on_square(2000, 100.0, 0.0)
    error = modelling_error(_in_frame(points), _in_frame(nodes), triangles)
    assert error.paper_mean_mm == pytest.approx(0.0, abs=1e-9)
    assert error.strict_mean_mm == pytest.approx(0.0, abs=1e-3)  # float32 inside Open3D
    assert error.points_without_patch == 0
    assert error.quantisation_mean_mm > 5.0


def test_points_2_mm_off_the_plane_are_2_mm_off_in_both_measures():
    nodes, triangles = _triangulated_square()
    points = _points_on_square(2000, 100.0, 2.0)
    error = modelling_error(_in_frame(points), _in_frame(nodes), triangles)
    assert error.paper_mean_mm == pytest.approx(2.0, abs=1e-9)
    assert error.paper_std_mm == pytest.approx(0.0, abs=1e-9)
    assert error.strict_mean_mm == pytest.approx(2.0, abs=1e-3)
    assert error.strict_std_mm == pytest.approx(0.0, abs=1e-3)


def test_the_patch_distance_is_to_the_triangles_not_their_planes():
    # Every triangle of a bumpy fan has the hub, node 0, as a corner: with every point given
    # node 0, each point's patch is the whole fan, and its distance is the mesh distance
    # (Open3D's, in float32). The planes of the triangles would pass nearer than the triangles
    # for points beyond the fan's rim: the paper's measure, so computed, would flatter.
    angle = np.linspace(0.0, 2 * np.pi, 7)[:-1]
    rim = np.column_stack([30 * np.cos(angle), 30 * np.sin(angle), [0, 8, -5, 6, -9, 3]])
    nodes = np.vstack([[0.0, 0.0, 2.0], rim])
    triangles = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    points = np.random.default_rng(3).uniform(-40.0, 40.0, (3000, 3))
    hub = np.zeros(len(points), dtype=np.int64)
    patch = patch_distances_mm(points, nodes, triangles, hub)
    strict = mesh_distances_mm(points, nodes, triangles)
    np.testing.assert_allclose(patch, strict, atol=1e-4)
    corners = nodes[triangles]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    plane = np.abs(np.einsum("tk,ntk->nt", normal, points[:, None] - corners[None, :, 0]))
    assert np.mean(plane.min(axis=1) < patch - 1.0) > 0.3


def test_a_point_triangle_distance_is_to_face_edge_or_corner():
    triangle = np.array([[[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]])
    points = np.array([[2.0, 2, 5], [5, -3, 4], [-3, -4, 0], [20, 0, 0]])
    expected = [5.0, 5.0, 5.0, 10.0]  # above the face, off an edge, off a corner, in line
    np.testing.assert_allclose(point_triangle_distances_mm(points, triangle)[:, 0], expected)
    line = np.array([[[0.0, 0, 0], [10, 0, 0], [20, 0, 0]]])  # no area: its edges
    assert point_triangle_distances_mm(np.array([[5.0, 3, 4]]), line)[0, 0] == pytest.approx(5)


def test_random_points_round_a_sphere_mesh():
    mesh = o3d.geometry.TriangleMesh.create_icosahedron(radius=100.0).subdivide_loop(2)
    nodes, triangles = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    nodes = 100.0 * nodes / np.linalg.norm(nodes, axis=1, keepdims=True)
    direction = np.random.default_rng(5).normal(size=(5000, 3))
    radius = np.random.default_rng(6).uniform(90.0, 110.0, (5000, 1))
    points = direction / np.linalg.norm(direction, axis=1, keepdims=True) * radius
    error = modelling_error(points, nodes, triangles, covered_mm=5.0)
    # The patch at a point's nearest node is part of the mesh and has that node as a corner:
    # strict <= paper <= quantisation, point by point (strict in Open3D's float32).
    assert error.strict_mean_mm <= error.paper_mean_mm + 1e-4
    assert error.paper_mean_mm < error.quantisation_mean_mm
    assert error.strict_mean_mm == pytest.approx(5.0, abs=0.3)  # |r - 100| for r in 90 … 110
    assert error.coverage == pytest.approx(0.5, abs=0.03)  # |r - 100| <= 5 for half of them


def test_quantisation_is_the_distance_to_the_nearest_node():
    rng = np.random.default_rng(7)
    nodes = rng.uniform(0.0, 100.0, (40, 3))
    points = rng.uniform(0.0, 100.0, (500, 3))
    brute = np.linalg.norm(points[:, None] - nodes[None], axis=2).min(axis=1)
    error = modelling_error(points, nodes, np.array([[0, 1, 2]]))
    assert error.quantisation_mean_mm == pytest.approx(brute.mean(), rel=1e-12)
    assert error.quantisation_std_mm == pytest.approx(brute.std(), rel=1e-12)


def test_points_at_a_node_without_patches_fall_back_to_the_node():
    nodes = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [100, 100, 100]])
    points = np.array([[2.0, 2, 3], [100, 100, 104], [103, 100, 100]])
    node = np.array([0, 3, 3])
    error = modelling_error(points, nodes, np.array([[0, 1, 2]]), node)
    assert error.points_without_patch == 2
    assert error.paper_mean_mm == pytest.approx((3.0 + 4.0 + 3.0) / 3)
    assert np.isnan(patch_distances_mm(points, nodes, np.array([[0, 1, 2]]), node)[1:]).all()
    assert error.as_dict()["points_without_patch"] == 2


def test_a_model_without_triangles_has_no_strict_error():
    nodes = np.array([[0.0, 0, 0], [10, 0, 0]])
    error = modelling_error(np.array([[1.0, 1, 0], [9, 0, 1]]), nodes, np.empty((0, 3), int))
    assert np.isnan(error.strict_mean_mm) and error.coverage == 0.0
    assert error.points_without_patch == 2
    assert error.paper_mean_mm == pytest.approx(error.quantisation_mean_mm)


def test_bad_input_is_refused():
    nodes = np.zeros((3, 3))
    with pytest.raises(ValueError, match="points_mm"):
        modelling_error(np.zeros((0, 3)), nodes, np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="triangles"):
        modelling_error(np.zeros((1, 3)), nodes, np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="node_of_point"):
        modelling_error(np.zeros((1, 3)), nodes, np.array([[0, 1, 2]]), np.array([5]))
