"""Occupancy evidence: hits, misses where rays pass through measured points, clamping, and a
surface that stays while an object taken away goes — on hand-made rays with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from stripescan.triangulation.free_space import FreeSpace
from stripescan.triangulation.occupancy import CLAMP, HIT, MISS, Occupancy
from stripescan.triangulation.voxels import Lattice, VoxelGrid

LATTICE = Lattice()  # 10 mm voxels from the origin
CAMERA = np.array([505.0, 505.0, 1005.0])


def _grid(x: np.ndarray, y: np.ndarray, z: float) -> np.ndarray:
    """Points on the plane at height ``z`` (mm) at every (x, y) of the two ranges."""
    xx, yy = np.meshgrid(x, y)
    return np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])


def _scan(occupancy: Occupancy, grid: VoxelGrid, points: np.ndarray) -> None:
    """One scan from CAMERA, with the voxels measured so far, then the points measured."""
    occupancy.integrate(CAMERA, points, grid.voxels() if len(grid) else None)
    grid.add(points)


def test_hits_are_occupied_and_the_voxels_the_rays_crossed_are_free():
    occupancy = Occupancy(LATTICE)
    floor = _grid(np.arange(450.0, 560.0, 2.0), np.arange(450.0, 560.0, 2.0), 3.0)
    occupancy.integrate(CAMERA, floor)
    # The box followed: the points' voxels and two more on every side.
    below, on, above = LATTICE.index(np.array([[505, 505, -15], [505, 505, 3], [505, 505, 20]]))
    assert occupancy.at(on[None])[0] == pytest.approx(HIT)
    assert occupancy.occupied(on[None])[0] and not occupancy.occupied(above[None])[0]
    assert occupancy.misses_at(np.array([[505.0, 505.0, 20.0]]))[0] == 1  # seen empty
    assert occupancy.at(below[None])[0] == 0.0  # behind the floor: unknown
    assert occupancy.scans == 1


def test_a_box_taken_away_goes_free_and_the_floor_behind_stays():
    occupancy, grid = Occupancy(LATTICE), VoxelGrid(LATTICE, None)
    xy = np.arange(470.0, 540.0, 1.0)
    box_top = _grid(xy, xy, 203.0)
    for _ in range(3):  # the box seen, three scans
        _scan(occupancy, grid, box_top)
    top = np.unique(LATTICE.index(box_top), axis=0)
    assert occupancy.occupied(top).all()
    floor = _grid(np.arange(400.0, 610.0, 1.0), np.arange(400.0, 610.0, 1.0), 3.0)
    _scan(occupancy, grid, floor)  # the box is gone: the rays go through to the floor
    assert not occupancy.occupied(top).any()
    assert np.all(occupancy.at(top) == np.float32(CLAMP[0]))  # many rays passed each centroid
    assert occupancy.misses_at(box_top).all()  # and they are free for the GNG's edges
    assert occupancy.occupied(np.unique(LATTICE.index(floor), axis=0)).all()


def test_rays_that_graze_a_surface_do_not_take_its_voxels_away():
    """Points on a floor seen at a slant: the rays to the far ones cross the near ones'
    voxels above the surface, farther than pass_mm from their centroids (1 mm up)."""
    occupancy, grid = Occupancy(LATTICE), VoxelGrid(LATTICE, None)
    camera = np.array([0.0, 5.0, 60.0])
    near = _grid(np.arange(200.0, 300.0, 1.0), np.array([5.0]), 1.0)
    far = _grid(np.arange(300.0, 900.0, 1.0), np.array([5.0]), 1.0)
    occupancy.integrate(camera, near)
    grid.add(near)
    near_voxels = np.unique(LATTICE.index(near), axis=0)
    occupancy.integrate(camera, far, grid.voxels())
    assert occupancy.occupied(near_voxels).all()
    # The rays to the far points did cross the last of them, just above their points: with
    # every crossing a miss, as OctoMap counts, each would have lost evidence.
    crossings = FreeSpace.carve(
        np.broadcast_to(camera, far.shape), far, LATTICE, within=(near_voxels[0], near_voxels[-1])
    )
    assert np.count_nonzero(crossings.misses_at(LATTICE.centres(near_voxels)) > 5) >= 2


def test_evidence_is_clamped_so_that_a_change_is_followed():
    occupancy = Occupancy(LATTICE)
    point = np.array([[505.0, 505.0, 3.0]])
    for _ in range(10):
        occupancy.integrate(CAMERA, point)
    assert occupancy.at(LATTICE.index(point))[0] == pytest.approx(HIT)  # one scan's worth
    assert MISS < 0 < HIT


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"hit": -0.1}, "expected hit > 0 > miss"),
        ({"clamp": (0.5, 2.0)}, "clamp low < 0 < high"),
        ({"pass_mm": 0.0}, "pass_mm, margin_mm: expected a positive distance"),
        ({"margin_mm": -1.0}, "pass_mm, margin_mm: expected a positive distance"),
    ],
)
def test_bad_parameters_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        Occupancy(LATTICE, **options)


def test_a_grid_forgets_discarded_voxels_as_if_their_points_never_came():
    grid = VoxelGrid(LATTICE, None)
    points = np.array([[5.0, 5.0, 5.0], [6.0, 5.0, 5.0], [25.0, 5.0, 5.0]])
    grid.add(points)
    assert grid.discard(np.array([[0, 0, 0], [7, 7, 7]])) == 1
    kept = grid.voxels()
    assert kept.ijk.tolist() == [[2, 0, 0]] and grid.points == 1
    grid.add(points[:1])
    assert grid.voxels().centroid_mm[0].tolist() == [5.0, 5.0, 5.0]  # the old points are gone
