"""The sparse voxel grid: the fixed lattice, bounds, order-free accumulation, merging, memory
in proportion to occupied voxels, noise rejection and the scores of voxel sets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from stripescan.triangulation.voxels import (
    INDEX_MAX,
    INDEX_MIN,
    Lattice,
    VoxelGrid,
    Voxels,
    compare_voxels,
)


def _assert_same(a: Voxels, b: Voxels) -> None:
    np.testing.assert_array_equal(a.ijk, b.ijk)
    np.testing.assert_array_equal(a.hits, b.hits)
    np.testing.assert_allclose(a.centroid_mm, b.centroid_mm, rtol=0, atol=1e-9)


def test_a_point_on_a_face_belongs_to_the_upper_voxel():
    lattice = Lattice(voxel_mm=2.5, origin_mm=(-5.0, 2.5, 0.25))
    faces = np.array([[-5.0, 2.5, 0.25], [2.5, 10.0, 5.25], [-7.5, 0.0, -2.25]])
    np.testing.assert_array_equal(lattice.index(faces), [[0, 0, 0], [3, 3, 2], [-1, -1, -1]])
    # Not nextafter: a point within rounding of a face is on it, as (p - origin) rounds.
    below = faces - 1e-9
    np.testing.assert_array_equal(lattice.index(below), [[-1, -1, -1], [2, 2, 1], [-2, -2, -2]])


def test_default_lattice_is_the_papers_10_mm_from_the_world_origin():
    grid = VoxelGrid()
    assert grid.lattice == Lattice(10.0, (0, 0, 0)) == Lattice(10, [0.0, 0.0, 0.0])
    grid.add(np.array([[0.0, 0.0, 0.0], [10.0, 10.0, 999.999], [995.0, 0.0, 10.0]]))
    voxels = grid.voxels()
    np.testing.assert_array_equal(voxels.ijk, [[0, 0, 0], [1, 1, 99], [99, 0, 1]])
    np.testing.assert_array_equal(voxels.centres_mm, [[5, 5, 5], [15, 15, 995], [995, 5, 15]])


def test_centroid_is_the_mean_of_the_voxels_points():
    points = np.array([[1.0, 2.0, 3.0], [4.0, 6.0, 8.0], [7.0, 1.0, 9.5], [55.0, 55.0, 55.0]])
    voxels = VoxelGrid.from_points(points).voxels()
    np.testing.assert_array_equal(voxels.hits, [3, 1])
    np.testing.assert_allclose(voxels.centroid_mm, [points[:3].mean(axis=0), points[3]])


def test_bounds_take_the_low_corner_and_refuse_the_high_one():
    grid = VoxelGrid(bounds_mm=((0, 0, 0), (1000, 1000, 1000)))
    points = np.array(
        [
            [0.0, 0.0, 0.0],
            [999.9, 500.0, 500.0],
            [1000.0, 500.0, 500.0],
            [500.0, -1e-9, 500.0],
            [np.inf, 500.0, 500.0],
            [500.0, 500.0, -np.inf],
        ]
    )
    assert grid.add(points) == 2
    assert (grid.points, grid.outside, len(grid)) == (2, 4, 2)
    assert grid.add(np.empty((0, 3))) == 0
    assert (grid.points, grid.outside) == (2, 4)


def test_nan_refuses_the_whole_batch():
    grid = VoxelGrid.from_points(np.array([[5.0, 5.0, 5.0]]))
    with pytest.raises(ValueError, match="nan"):
        grid.add(np.array([[15.0, 5.0, 5.0], [np.nan, 5.0, 5.0]]))
    assert (len(grid), grid.points, grid.outside) == (1, 1, 0)


def test_indices_sort_and_unpack_across_the_whole_range():
    extremes = np.array([INDEX_MIN, -1, 0, INDEX_MAX], dtype=float) * 10.0 + 5.0
    # "ij" meshgrid rows run through (i, j, k) in lexicographic order.
    points = np.array(np.meshgrid(extremes, extremes, extremes, indexing="ij")).reshape(3, -1).T
    ijk = VoxelGrid.from_points(points[::-1], bounds_mm=None).voxels().ijk
    np.testing.assert_array_equal(ijk, Lattice().index(points))
    assert ijk.min() == INDEX_MIN and ijk.max() == INDEX_MAX


def test_lexicographic_order_with_mixed_signs():
    rng = np.random.default_rng(3)
    points = rng.uniform(-200.0, 200.0, size=(500, 3))
    ijk = VoxelGrid.from_points(points, bounds_mm=None).voxels().ijk
    order = np.lexsort((ijk[:, 2], ijk[:, 1], ijk[:, 0]))
    np.testing.assert_array_equal(order, np.arange(len(ijk)))
    assert ijk.min() < 0 < ijk.max()


def test_points_beyond_the_index_range_are_refused_with_the_range():
    grid = VoxelGrid(bounds_mm=None)
    grid.add(np.array([[5.0, 5.0, 5.0]]))
    far = (INDEX_MAX + 1) * 10.0
    with pytest.raises(ValueError, match=str(INDEX_MAX)):
        grid.add(np.array([[15.0, 5.0, 5.0], [far, 5.0, 5.0]]))
    with pytest.raises(ValueError, match="finite"):
        grid.add(np.array([[np.inf, 5.0, 5.0]]))
    assert (len(grid), grid.points) == (1, 1)


def test_bounds_beyond_the_index_range_are_refused_up_front():
    with pytest.raises(ValueError, match="supported range"):
        VoxelGrid(bounds_mm=((0, 0, 0), (1e8, 1, 1)))
    with pytest.raises(ValueError, match="low < high"):
        VoxelGrid(bounds_mm=((0, 0, 0), (1000, 0, 1000)))


def test_memory_follows_occupied_voxels_not_the_bounds():
    # A 100 m cube is 10¹² voxels of 10 mm; a dense grid of it could not be allocated at all.
    grid = VoxelGrid(bounds_mm=((0, 0, 0), (100_000, 100_000, 100_000)))
    grid.add(np.array([[5.0, 5.0, 5.0], [99_995.0, 5.0, 5.0], [50_000.0, 7.0, 99_999.0]]))
    grid.add(np.array([[5.5, 5.5, 5.5], [1.0, 2.0, 99_999.0]]))
    assert len(grid) == 4
    assert grid.nbytes == 4 * 40
    voxels = grid.voxels()
    assert voxels.ijk.shape == (4, 3) and voxels.hits.shape == (4,)
    assert voxels.centroid_mm.shape == (4, 3)


@st.composite
def _points_and_batches(draw):
    # Coordinates on a 2.5 mm grid put many points exactly on voxel faces and many in one voxel.
    n = draw(st.integers(1, 60))
    steps = draw(hnp.arrays(np.int64, (n, 3), elements=st.integers(-12, 12)))
    jitter = draw(hnp.arrays(np.float64, (n, 3), elements=st.sampled_from([0.0, 0.3, 1.7])))
    points = steps * 2.5 + jitter
    order = draw(st.permutations(range(n)))
    cuts = sorted(draw(st.lists(st.integers(0, n), max_size=5)))
    return points, np.split(points[order], cuts)


@given(_points_and_batches())
def test_any_split_and_order_gives_the_same_voxels(case):
    points, batches = case
    one = VoxelGrid.from_points(points, bounds_mm=None)
    split = VoxelGrid(bounds_mm=None)
    for batch in batches:
        split.add(batch)
    _assert_same(split.voxels(), one.voxels())
    assert (split.points, len(split)) == (one.points, len(one))


@given(_points_and_batches())
def test_merged_grids_equal_one_grid(case):
    points, batches = case
    bounds = ((-20.0, -20.0, -20.0), (20.0, 20.0, 20.0))
    one = VoxelGrid.from_points(points, bounds_mm=bounds)
    merged = VoxelGrid(bounds_mm=bounds)
    for group in (batches[::2], batches[1::2]):
        part = VoxelGrid(bounds_mm=bounds)
        for batch in group:
            part.add(batch)
        merged.merge(part)
    _assert_same(merged.voxels(), one.voxels())
    assert (merged.points, merged.outside) == (one.points, one.outside)


def test_a_few_new_voxels_after_many_are_counted_everywhere():
    # The grid keeps voxels first seen late apart until they are many; nothing may miss them.
    rng = np.random.default_rng(5)
    first = rng.permutation(np.array(np.meshgrid(*[np.arange(6)] * 3)).reshape(3, -1).T)
    grid = VoxelGrid.from_points(first * 10.0 + 5.0)
    late = np.array([[905.0, 5.0, 5.0], [5.0, 905.0, 5.0], [15.0, 15.0, 15.0], [-5.0, 0.0, 0.0]])
    assert grid.add(late) == 3
    assert (len(grid), grid.nbytes, grid.points, grid.outside) == (218, 218 * 40, 219, 1)
    copy = VoxelGrid()
    copy.merge(grid)
    for voxels in (copy.voxels(), grid.voxels()):
        assert len(voxels) == 218
        assert voxels.hits.sum() == 219
        assert {(90, 0, 0), (0, 90, 0)} <= set(map(tuple, voxels.ijk.tolist()))
        np.testing.assert_array_equal(voxels.hits[voxels.ijk.tolist().index([1, 1, 1])], 2)


def test_merge_needs_the_same_lattice_and_bounds():
    grid = VoxelGrid()
    with pytest.raises(ValueError, match="lattice"):
        grid.merge(VoxelGrid(Lattice(voxel_mm=5.0)))
    with pytest.raises(ValueError, match="lattice"):
        grid.merge(VoxelGrid(Lattice(origin_mm=(1.0, 0.0, 0.0))))
    with pytest.raises(ValueError, match="bounds"):
        grid.merge(VoxelGrid(bounds_mm=None))


def test_merge_with_itself_doubles_every_count():
    grid = VoxelGrid.from_points(np.array([[5.0, 5.0, 5.0], [6.0, 6.0, 6.0], [25.0, 5.0, 5.0]]))
    before = grid.voxels()
    grid.merge(grid)
    after = grid.voxels()
    np.testing.assert_array_equal(after.hits, 2 * before.hits)
    np.testing.assert_allclose(after.centroid_mm, before.centroid_mm)
    assert grid.points == 6


def test_min_hits_drops_sparse_voxels():
    points = np.array([[5.0, 5.0, 5.0]] * 3 + [[15.0, 5.0, 5.0]] * 2 + [[25.0, 5.0, 5.0]])
    grid = VoxelGrid.from_points(points)
    np.testing.assert_array_equal(grid.voxels(min_hits=2).ijk, [[0, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(grid.voxels(min_hits=3).hits, [3])
    assert len(grid.voxels(min_hits=4)) == 0
    with pytest.raises(ValueError, match="min_hits"):
        grid.voxels(min_hits=0)


def test_lattice_refuses_bad_sizes_and_origins():
    for voxel in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="voxel_mm"):
            Lattice(voxel_mm=voxel)
    with pytest.raises(ValueError, match="origin_mm"):
        Lattice(origin_mm=(0.0, 0.0))


def test_voxels_refuse_mismatched_arrays():
    with pytest.raises(ValueError, match="hits"):
        Voxels(np.zeros((2, 3), np.int64), np.ones(3, np.int64), np.zeros((2, 3)), Lattice())


def test_compare_voxels_counts_sets():
    truth = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [-1, 5, 3]])
    found = np.array([[1, 0, 0], [-1, 5, 3], [9, 9, 9], [1, 0, 0]])  # one repeated row
    score = compare_voxels(found, truth)
    assert (score.true_positive, score.false_positive, score.false_negative) == (2, 1, 2)
    assert score.precision == pytest.approx(2 / 3)
    assert score.recall == pytest.approx(2 / 4)
    assert score.iou == pytest.approx(2 / 5)


def test_compare_voxels_with_nothing_found():
    score = compare_voxels(np.empty((0, 3), np.int64), np.array([[0, 0, 0]]))
    assert (score.true_positive, score.false_negative) == (0, 1)
    assert math.isnan(score.precision) and score.recall == 0.0 and score.iou == 0.0
