"""A GNG graph as obstacles (connected components) and polygon patches (triangles)."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import Delaunay
from scipy.spatial.transform import Rotation

from stripescan.modeling.gng import GrowingNeuralGas
from stripescan.modeling.patches import complete_faces, model_graph
from tests.helpers.point_sets import cube_surface


def test_components_are_clusters_and_triangles_are_patches():
    # Nodes 0-3: two triangles sharing edge 1-2; nodes 4-6: a chain; node 7: alone.
    edges = np.array([[0, 1], [1, 2], [2, 0], [1, 3], [3, 2], [4, 5], [6, 5]])
    model = model_graph(8, edges)
    assert model.n_clusters == 3
    assert model.cluster.tolist() == [0, 0, 0, 0, 1, 1, 1, 2]
    assert model.triangles.tolist() == [[0, 1, 2], [1, 2, 3]]


def test_left_out_nodes_take_their_edges_with_them():
    edges = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [3, 4]])
    keep = np.array([True, True, True, False, True])
    model = model_graph(5, edges, keep)
    assert model.cluster.tolist() == [0, 0, 0, -1, 1]
    assert model.triangles.tolist() == [[0, 1, 2]]


def test_bad_edges_are_refused():
    with pytest.raises(ValueError, match="node indices"):
        model_graph(3, np.array([[0, 3]]))


def test_a_gng_of_two_boxes_makes_two_obstacles_with_patches():
    rng = np.random.default_rng(2)
    boxes = [rng.uniform(0, 50, (3000, 3)), rng.uniform(0, 50, (3000, 3)) + [300, 0, 0]]
    points = np.vstack(boxes)
    gng = GrowingNeuralGas(60, n_signals=80_000, random_state=1).fit(points)
    winners = np.zeros(len(gng.nodes_), dtype=bool)
    winners[np.unique(gng.nearest_node(points))] = True
    model = model_graph(len(gng.nodes_), gng.edges_, winners)
    assert model.n_clusters == 2
    sides = gng.nodes_[winners, 0] > 150
    labels = model.cluster[winners]
    assert len(set(labels[sides])) == 1 and len(set(labels[~sides])) == 1
    assert len(model.triangles) > 10


def _area_mm2(nodes: np.ndarray, triangles: np.ndarray) -> float:
    a, b, c = (nodes[triangles[:, k]] for k in range(3))
    return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def _triangles_per_edge(edges: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    sides = np.sort(triangles[:, [[0, 1], [0, 2], [1, 2]]], axis=2).reshape(-1, 2)
    return np.array([np.all(sides == edge, axis=1).sum() for edge in edges])


def _lattice(n: int, spacing_mm: float, jitter_mm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """n × n nodes on a square lattice in z = 0 joined only to their 4 neighbours."""
    rng = np.random.default_rng(4)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    nodes = np.column_stack([i.ravel() * spacing_mm, j.ravel() * spacing_mm, np.zeros(n * n)])
    nodes[:, :2] += rng.uniform(-jitter_mm, jitter_mm, (n * n, 2))
    index = np.arange(n * n).reshape(n, n)
    edges = np.vstack(
        [np.column_stack([index[:-1].ravel(), index[1:].ravel()]),
         np.column_stack([index[:, :-1].ravel(), index[:, 1:].ravel()])]
    )  # fmt: skip
    return nodes, edges


def _rotated(nodes: np.ndarray) -> np.ndarray:
    """The nodes in another frame: turned about a slanted axis and moved (mm)."""
    return Rotation.from_rotvec([0.2, 0.4, 0.6]).apply(nodes) + [120.0, -40.0, 800.0]


def test_a_lattice_without_triangles_is_covered_by_them():
    nodes, edges = _lattice(7, 10.0)
    assert len(model_graph(len(nodes), edges).triangles) == 0
    mended, triangles = complete_faces(_rotated(nodes), edges)
    assert len(mended) == len(edges) + 36  # one diagonal per cell
    assert len(triangles) == 72
    assert _area_mm2(nodes, triangles) == pytest.approx(60.0 * 60.0)
    assert np.all(_triangles_per_edge(mended, triangles) <= 2)
    assert np.array_equal(triangles, model_graph(len(nodes), mended).triangles)


def test_each_quadrilateral_is_split_by_its_shorter_diagonal():
    nodes, edges = _lattice(6, 10.0, jitter_mm=2.0)
    mended, triangles = complete_faces(nodes, edges)
    added = {tuple(edge) for edge in mended.tolist()} - {tuple(sorted(e)) for e in edges.tolist()}
    assert len(added) == 25 and len(triangles) == 50
    for i in range(5):
        for j in range(5):
            a, b, c, d = 6 * i + j, 6 * (i + 1) + j, 6 * (i + 1) + j + 1, 6 * i + j + 1
            shorter = min(
                [(a, c), (b, d)], key=lambda pair: np.linalg.norm(nodes[pair[0]] - nodes[pair[1]])
            )
            assert tuple(sorted(shorter)) in added
    assert np.array_equal(triangles, complete_faces(_rotated(nodes), edges)[1])  # any frame


def test_a_triangulation_is_left_unchanged():
    rng = np.random.default_rng(8)
    xy = rng.uniform(0.0, 200.0, (300, 2))
    nodes = np.column_stack([xy, 10.0 * np.sin(xy[:, 0] / 50.0)])
    delaunay = np.sort(Delaunay(xy).simplices, axis=1)
    edges = np.unique(np.sort(delaunay[:, [[0, 1], [0, 2], [1, 2]]], axis=2).reshape(-1, 2), axis=0)
    mended, triangles = complete_faces(nodes, edges)
    assert np.array_equal(mended, edges)
    assert np.array_equal(triangles, np.unique(delaunay, axis=0))


def test_a_closed_triangulated_surface_is_left_unchanged():
    sphere = o3d.geometry.TriangleMesh.create_icosahedron(radius=100.0).subdivide_loop(2)
    nodes = np.asarray(sphere.vertices)
    faces = np.unique(np.sort(np.asarray(sphere.triangles), axis=1), axis=0)
    edges = np.unique(np.sort(faces[:, [[0, 1], [0, 2], [1, 2]]], axis=2).reshape(-1, 2), axis=0)
    mended, triangles = complete_faces(nodes, edges)
    assert np.array_equal(mended, edges) and np.array_equal(triangles, faces)


def test_of_two_crossing_diagonals_the_longer_goes():
    nodes = np.array([[0.0, 0, 0], [10, 0, 0], [11, 10, 0], [0, 10, 0]])
    edges = np.array([[0, 1], [1, 2], [2, 3], [0, 3], [0, 2], [1, 3]])
    assert len(model_graph(4, edges).triangles) == 4  # overlapping
    mended, triangles = complete_faces(nodes, edges)
    assert [1, 3] in mended.tolist() and [0, 2] not in mended.tolist()
    assert triangles.tolist() == [[0, 1, 3], [1, 2, 3]]


def test_a_tetrahedron_is_a_closed_surface_not_a_crossing():
    nodes = np.array([[0.0, 0, 0], [10, 0, 0], [5, 8.66, 0], [5, 2.89, 8.16]])
    edges = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
    mended, triangles = complete_faces(nodes, edges)
    assert np.array_equal(mended, edges) and len(triangles) == 4


def test_the_lid_under_a_corner_node_is_dropped():
    # Node 0 is a box corner joined to 1, 2, 3, which are joined to each other and each pair
    # to an outer node 4, 5, 6: every side of triangle 1-2-3 lies in three triangles.
    corner = np.array([[0.0, 0, 0]])
    ring = 10.0 * np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]])
    outer = 12.0 * np.array([[1.0, 1, -0.5], [-0.5, 1, 1], [1, -0.5, 1]])
    nodes = np.vstack([corner, ring, outer])
    edges = [[0, 1], [0, 2], [0, 3], [1, 2], [2, 3], [1, 3], [1, 4], [2, 4], [2, 5], [3, 5]]
    edges = np.array([*edges, [1, 6], [3, 6]])
    _, triangles = complete_faces(nodes, edges)
    assert triangles.tolist() == [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 4], [1, 3, 6], [2, 3, 5]]


def _ring_with_hole(sides: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A flat ring of triangles round a ``sides``-gon hole: nodes, edges and the area (mm²)
    of its outer polygon."""
    inner = 2 * np.pi * np.arange(sides) / sides
    outer = inner + np.pi / sides
    nodes = np.vstack(
        [np.column_stack([10 * np.cos(inner), 10 * np.sin(inner), np.zeros(sides)]),
         np.column_stack([20 * np.cos(outer), 20 * np.sin(outer), np.zeros(sides)])]
    )  # fmt: skip
    k = np.arange(sides)
    following = (k + 1) % sides
    edges = np.vstack(
        [np.column_stack([k, following]), np.column_stack([sides + k, sides + following]),
         np.column_stack([k, sides + k]), np.column_stack([following, sides + k])]
    )  # fmt: skip
    return nodes, edges, 0.5 * sides * 20.0**2 * np.sin(2 * np.pi / sides)


@pytest.mark.parametrize("sides", [4, 5, 6])
def test_small_holes_are_closed_and_the_rim_is_kept(sides):
    nodes, edges, area = _ring_with_hole(sides)
    mended, triangles = complete_faces(nodes, edges)
    assert len(triangles) == 2 * sides + sides - 2
    assert _area_mm2(nodes, triangles) == pytest.approx(area)
    per_edge = _triangles_per_edge(mended, triangles)
    assert np.all(per_edge <= 2) and np.sum(per_edge == 1) == sides  # only the outer rim


def test_a_larger_hole_stays_open():
    nodes, edges, _ = _ring_with_hole(7)
    mended, triangles = complete_faces(nodes, edges)
    assert np.array_equal(mended, np.unique(np.sort(edges, axis=1), axis=0))
    assert len(triangles) == 14


def test_complete_faces_leaves_out_nodes_and_checks_positions():
    nodes, edges = _lattice(3, 10.0)
    keep = np.ones(9, dtype=bool)
    keep[8] = False
    mended, triangles = complete_faces(nodes, edges, keep)
    assert not np.isin(8, mended) and len(triangles) == 6
    with pytest.raises(ValueError, match="nodes_mm"):
        complete_faces(nodes[:, :2], edges)


def test_a_gng_of_a_cube_surface_is_closed_by_face_completion():
    points = cube_surface(6000)
    gng = GrowingNeuralGas(150, n_signals=30_000, insertion_interval=100, random_state=0).fit(
        points
    )
    node = gng.nearest_node(points)
    winners = np.zeros(len(gng.nodes_), dtype=bool)
    winners[node] = True
    before = model_graph(len(gng.nodes_), gng.edges_, winners).triangles
    mended, after = complete_faces(gng.nodes_, gng.edges_, winners)

    def covered(triangles: np.ndarray) -> float:
        """Fraction of the points whose nearest node has a patch."""
        return float(np.isin(node, triangles).mean())

    # Measured with seed 0: 0.9935 → 1; area 0.61 → 0.87 of the cube's (the nodes cut its
    # edges and corners); edges in two triangles 253 of 400 → all 444 (a closed surface).
    assert covered(after) == 1.0 and covered(before) <= covered(after)
    assert (
        _area_mm2(gng.nodes_, before) < 0.7 * 60_000 < 0.85 * 60_000 < _area_mm2(gng.nodes_, after)
    )
    per_edge = _triangles_per_edge(mended, after)
    assert np.all(per_edge <= 2) and np.mean(per_edge == 2) > 0.98
