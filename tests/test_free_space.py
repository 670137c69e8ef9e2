"""Free space: the voxels camera rays crossed on their way to the points, and its PLY file."""

from __future__ import annotations

import numpy as np
import pytest

from stripescan.triangulation.free_space import (
    FreeSpace,
    read_free_space_ply,
    write_free_space_ply,
)
from stripescan.triangulation.ply import write_points_ply
from stripescan.triangulation.voxels import Lattice

LATTICE = Lattice(10.0, (3.0, -2.0, 1.0))


def _sampled(origin: np.ndarray, end: np.ndarray, box: FreeSpace) -> np.ndarray:
    """The crossed voxels of one ray, found by sampling it a thousandth of a voxel apart: the
    voxels its samples fall in inside the box, less the one it ends in."""
    t = np.linspace(0.0, 1.0, int(np.linalg.norm(end - origin) / 1e-2) + 2)[:, None]
    ijk = np.unique(LATTICE.index(origin + t * (end - origin)), axis=0)
    ijk = ijk[~np.all(ijk == LATTICE.index(end[None])[0], axis=1)]
    inside = np.all((ijk >= box.low) & (ijk < box.low + box.misses.shape), axis=1)
    return ijk[inside]


def test_each_ray_counts_the_voxels_it_crosses_before_the_one_it_ends_in():
    rng = np.random.default_rng(0)
    ends = rng.uniform(0.0, 200.0, (40, 3))
    origins = ends + rng.normal(0.0, 1.0, (40, 3)) * [80.0, 80.0, 300.0]
    free = FreeSpace.carve(origins, ends, LATTICE)
    total = np.zeros_like(free.misses)
    for origin, end in zip(origins, ends, strict=True):
        one = FreeSpace.carve(origin[None], end[None], LATTICE)
        expected = _sampled(origin, end, one)
        ijk, misses = one.crossed()
        assert np.array_equal(ijk, expected[np.lexsort(expected.T[::-1])])
        assert np.all(misses == 1)
        np.add.at(total, tuple((_sampled(origin, end, free) - free.low).T), 1)
    # In the box of all the rays, each ray is counted once in each voxel it crosses there.
    assert np.array_equal(free.misses, total) and free.misses.sum() > 200


def test_the_box_is_the_points_extent_padded_and_counts_outside_are_zero():
    ends = np.array([[5.0, 5.0, 5.0], [95.0, 5.0, 5.0]])
    free = FreeSpace.carve(ends + [0.0, 0.0, 500.0], ends, LATTICE)
    assert np.array_equal(free.low, LATTICE.index(ends).min(axis=0) - 2)
    assert free.misses.shape == (14, 5, 5)
    above = ends + [0.0, 0.0, 15.0]
    assert np.all(free.misses_at(above) == 2 - 1)  # each column crossed once, by its own ray
    assert np.all(free.misses_at(ends) == 0)  # the voxel a ray ends in is not crossed
    assert np.all(free.misses_at(ends + [0.0, 0.0, 1000.0]) == 0)  # outside the box


def test_the_order_of_the_rays_does_not_matter():
    rng = np.random.default_rng(1)
    ends = rng.uniform(0.0, 300.0, (500, 3))
    origins = np.tile([150.0, 150.0, 900.0], (500, 1))
    order = rng.permutation(500)
    a = FreeSpace.carve(origins, ends, LATTICE)
    b = FreeSpace.carve(origins[order], ends[order], LATTICE)
    assert np.array_equal(a.misses, b.misses) and np.array_equal(a.low, b.low)


def test_a_ray_without_an_origin_is_refused():
    with pytest.raises(ValueError, match="one origin per point"):
        FreeSpace.carve(np.zeros((2, 3)), np.ones((3, 3)), LATTICE)
    with pytest.raises(ValueError, match="origins_mm: expected finite"):
        FreeSpace.carve(np.full((1, 3), np.nan), np.ones((1, 3)), LATTICE)


def test_the_ply_file_gives_back_the_crossed_voxels(tmp_path):
    rng = np.random.default_rng(2)
    ends = rng.uniform(0.0, 300.0, (300, 3))
    free = FreeSpace.carve(np.tile([150.0, 150.0, 900.0], (300, 1)), ends, LATTICE)
    path = tmp_path / "free-space.ply"
    assert write_free_space_ply(path, free)
    back = read_free_space_ply(path, LATTICE.voxel_mm)
    assert back.lattice == LATTICE
    for got, expected in zip(back.crossed(), free.crossed(), strict=True):
        assert np.array_equal(got, expected)
    assert not write_free_space_ply(tmp_path / "none.ply", FreeSpace.carve(ends, ends, LATTICE))
    assert not (tmp_path / "none.ply").exists()


def test_a_ply_file_that_is_no_free_space_is_refused_by_name(tmp_path):
    path = tmp_path / "voxels.ply"
    write_points_ply(path, np.array([[5.0, 5.0, 5.0]]), {"i": np.array([0])})
    with pytest.raises(ValueError, match=r"voxels\.ply: field 'j': expected it"):
        read_free_space_ply(path, 10.0)
    fields = {name: np.array([0, 0]) for name in ("i", "j", "k")}
    write_points_ply(path, np.array([[5.0, 5.0, 5.0], [7.0, 5.0, 5.0]]), {**fields,
                     "misses": np.array([1, 1])})  # fmt: skip
    with pytest.raises(ValueError, match="fields i, j, k: expected the voxel indices"):
        read_free_space_ply(path, 10.0)
