"""Obstacles as GNG clusters: count, box, centroid, posture and extent; the whole modelling."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from stripescan.modeling.graph_objects import SpaceEvidence
from stripescan.modeling.obstacles import describe_obstacles, model_obstacles
from stripescan.triangulation.free_space import FreeSpace
from stripescan.triangulation.voxels import Lattice
from tests.helpers.point_sets import cube_surface


def _box_points(n: int, size_mm: tuple[float, float, float], seed: int) -> np.ndarray:
    """``n`` points uniform in a box centred on the origin with edges ``size_mm`` along x, y, z."""
    return np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 3)) * size_mm


def test_a_turned_box_has_its_edges_as_axes_and_lengths_as_extent():
    rotation = Rotation.from_rotvec([0.4, -0.2, 0.9]).as_matrix()
    centre = np.array([1200.0, -300.0, 450.0])
    points = _box_points(20_000, (200.0, 100.0, 40.0), seed=1) @ rotation.T + centre
    (obstacle,) = describe_obstacles(points, np.zeros(len(points), dtype=np.int64), np.array([0]))
    assert obstacle.cluster == 0 and obstacle.n_points == 20_000
    assert np.allclose(obstacle.centroid_mm, centre, atol=1.0)
    assert np.array_equal(obstacle.bbox_min_mm, points.min(axis=0))
    assert np.array_equal(obstacle.bbox_max_mm, points.max(axis=0))
    # Rows are the box's x, y, z edges (columns of the rotation) by decreasing length.
    assert np.allclose(np.abs(obstacle.axes @ rotation), np.eye(3), atol=0.02)
    assert np.allclose(obstacle.extent_mm, [200.0, 100.0, 40.0], atol=2.0)
    assert np.allclose(obstacle.axes @ obstacle.axes.T, np.eye(3), atol=1e-12)


def test_axes_are_right_handed_with_a_deterministic_sign():
    points = _box_points(5000, (90.0, 50.0, 20.0), seed=2)
    for flip in (np.diag([1.0, 1, 1]), np.diag([-1.0, 1, 1]), np.diag([1.0, -1, -1])):
        (obstacle,) = describe_obstacles(points @ flip, np.zeros(5000, dtype=np.int64), [0])
        assert np.linalg.det(obstacle.axes) == pytest.approx(1.0)
        for axis in obstacle.axes[:2]:
            assert axis[np.argmax(np.abs(axis))] > 0
        assert np.allclose(np.abs(obstacle.axes), np.eye(3), atol=0.05)
        assert np.allclose(obstacle.axes[:2], np.eye(3)[:2], atol=0.05)


def test_points_go_to_their_nodes_cluster_and_left_out_nodes_drop_theirs():
    near = _box_points(300, (10.0, 10.0, 10.0), seed=3)
    far = _box_points(200, (10.0, 10.0, 10.0), seed=4) + 500.0
    stray = np.array([[250.0, 250.0, 250.0]])
    points = np.vstack([near, far, stray])
    node = np.concatenate([np.full(300, 1), np.full(200, 2), [0]])
    obstacles = describe_obstacles(points, node, np.array([-1, 1, 0]))
    assert [(o.cluster, o.n_points) for o in obstacles] == [(0, 200), (1, 300)]
    assert np.allclose(obstacles[0].centroid_mm, far.mean(axis=0))


def test_an_obstacle_reads_as_plain_yaml():
    (obstacle,) = describe_obstacles(_box_points(50, (3.0, 2.0, 1.0), 5), np.zeros(50, int), [0])
    record = yaml.safe_load(yaml.safe_dump(obstacle.as_dict()))
    assert record["n_points"] == 50 and len(record["axes"]) == 3
    assert record["extent_mm"] == pytest.approx(obstacle.extent_mm.tolist())


def test_bad_nodes_are_refused():
    with pytest.raises(ValueError, match="node_of_point"):
        describe_obstacles(np.zeros((2, 3)), np.array([0, 3]), np.array([0, 0]))


def test_two_separated_cubes_are_modelled_as_two_obstacles():
    left = cube_surface(4000, corner_mm=(0.0, 0.0, 0.0), seed=0)
    right = cube_surface(4000, corner_mm=(400.0, 50.0, 0.0), seed=1)
    points = np.vstack([left, right])
    model = model_obstacles(
        points, 100, gng_params={"insertion_interval": 100, "n_signals": 40_000}
    )
    assert len(model.obstacles) == 2
    assert set(model.cluster.tolist()) == {0, 1}
    left_cluster = model.cluster_of_point[:4000]
    assert len(set(left_cluster.tolist())) == 1
    assert set(model.cluster_of_point[4000:].tolist()) == {1 - left_cluster[0]}
    by_cluster = {o.cluster: o for o in model.obstacles}
    assert np.allclose(by_cluster[left_cluster[0]].centroid_mm, [50.0, 50.0, 50.0], atol=2.0)
    assert np.allclose(by_cluster[1 - left_cluster[0]].bbox_min_mm, [400.0, 50.0, 0.0])
    # Every node wins a point, and a closed cube surface of K nodes has 2K - 4 triangles:
    # measured, both cubes' are closed (192 triangles over 100 nodes).
    assert np.array_equal(np.unique(model.node_of_point), np.arange(len(model.nodes_mm)))
    assert len(model.triangles) >= 0.95 * (2 * len(model.nodes_mm) - 8)
    assert np.all(model.cluster[model.triangles] == model.cluster[model.triangles[:, :1]])
    # Measured: paper 4.22 ± 3.14 mm (to the triangles, not their planes), strict 4.22 ± 3.1
    # mm, quantisation 12.1 ± 4.3 mm; 95.3 % of the points within one voxel of the mesh.
    error = model.error
    assert error.points_without_patch == 0
    assert 0 < error.strict_mean_mm <= error.paper_mean_mm + 1e-4
    assert error.paper_mean_mm < error.quantisation_mean_mm < 15.0
    assert error.coverage > 0.9
    report = yaml.safe_load(yaml.safe_dump(model.as_dict()))
    assert report["n_nodes"] == 100 and len(report["obstacles"]) == 2


def _two_cubes_seen_from_above(gap_mm: float, into_the_gap: bool):
    """Two 100 mm cubes ``gap_mm`` apart along x, seen by a camera 1 m above the gap: the rays
    to the cubes' tops and, when ``into_the_gap``, to a floor 200 mm below them where it shows
    around and between them; the cubes' points, every measured point and the free space."""
    cubes = np.vstack([
        cube_surface(3000, corner_mm=(0.0, 0.0, 0.0), seed=0),
        cube_surface(3000, corner_mm=(100.0 + gap_mm, 0.0, 0.0), seed=1),
    ])  # fmt: skip
    x, y = np.meshgrid(np.arange(-99.0, 300.0 + gap_mm, 4.0), np.arange(-99.0, 200.0, 4.0))
    floor = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, -200.0)])
    camera = np.array([100.0 + gap_mm / 2, 50.0, 1100.0])
    # The floor shows where the ray to it passes beside the cubes (their shadow left out).
    at_top = camera + (floor - camera) * ((camera[2] - 100.0) / (camera[2] + 200.0))
    hidden = (
        (at_top[:, 1] > 0)
        & (at_top[:, 1] < 100)
        & (at_top[:, 0] > 0)
        & ((at_top[:, 0] < 100) | ((at_top[:, 0] > 100 + gap_mm) & (at_top[:, 0] < 200 + gap_mm)))
    )
    tops = cubes[np.isclose(cubes[:, 2], 100.0)]
    seen = np.vstack([tops, floor[~hidden]]) if into_the_gap else tops
    free = FreeSpace.carve(np.tile(camera, (len(seen), 1)), seen, Lattice(10.0))
    return cubes, np.vstack([cubes, floor[~hidden]]), free


def test_an_edge_across_space_seen_empty_is_cut_and_one_across_space_unseen_is_not():
    """30 nodes (about 60 mm apart) link two cubes 40 mm apart: one object. With the rays
    that crossed the gap to the floor below, the links are cut: two objects, each of its own
    cube's points. With rays to the tops only, the gap was never seen: still one object."""
    cubes, measured, free = _two_cubes_seen_from_above(40.0, into_the_gap=True)
    seen = SpaceEvidence.of(free, measured, 15.0)
    _, measured, unseen = _two_cubes_seen_from_above(40.0, into_the_gap=False)
    never_seen = SpaceEvidence.of(unseen, measured, 15.0)
    for seed in range(5):
        assert len(model_obstacles(cubes, 30, random_state=seed).obstacles) == 1
        model = model_obstacles(cubes, 30, random_state=seed, evidence=seen)
        assert len(model.obstacles) == 2, seed
        assert np.all(model.cluster_of_point[:3000] == model.cluster_of_point[0])
        assert np.all(model.cluster_of_point[3000:] != model.cluster_of_point[0])
        model = model_obstacles(cubes, 30, random_state=seed, evidence=never_seen)
        assert len(model.obstacles) == 1, seed


def test_the_point_clusters_cross_check_the_objects():
    cubes, measured, free = _two_cubes_seen_from_above(40.0, into_the_gap=True)
    joined = model_obstacles(cubes, 30, gap_mm=15.0).cross_check
    assert joined.point_clusters == 2 and joined.adjusted_rand_index == pytest.approx(0.0)
    apart = model_obstacles(cubes, 30, gap_mm=15.0, evidence=SpaceEvidence.of(free, measured, 15.0))
    assert apart.cross_check.adjusted_rand_index == pytest.approx(1.0)
    assert apart.as_dict()["cross_check"]["point_clusters"] == 2


def test_a_cluster_of_fewer_points_than_min_points_is_noise():
    cube = cube_surface(3000, corner_mm=(0.0, 0.0, 0.0), seed=0)
    points = np.vstack(
        [cube, [[500.0, 500.0, 500.0], [501.0, 500.0, 500.0], [500.0, 502.0, 500.0]]]
    )
    kept = model_obstacles(points, 30)
    assert len(kept.obstacles) == 2
    model = model_obstacles(points, 30, min_points=5)
    assert [o.n_points for o in model.obstacles] == [3000]
    assert np.all(model.cluster_of_point[-3:] == -1) and np.all(model.cluster_of_point[:-3] == 0)
    assert np.count_nonzero(model.cluster < 0) >= 1
    assert np.all(model.cluster[model.triangles] >= 0)
