"""The sparse voxel grid's speed and memory beside a dense numpy grid of the same lattice.

Two million uniform random points in the paper's 1 m³ workspace (10 mm voxels, 100³ cells)
go in batches of 20,000 into a :class:`VoxelGrid` and, as the baseline, into dense count and
sum arrays through ``np.add.at``; both must end with the same counts. Memory is the bytes of
each one's arrays: after those points for 1 m³, and for the same points in 100 m³ bounds
(10 × 10 × 1 m), where the dense figure is its arrays' size, too big to be worth allocating.
Uniform points fill 86 % of the voxels, the sparse grid's worst case; a scan sees surfaces,
so the same is measured for as many points on three faces of the cube (3 % of the voxels).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.figures import Figure
from stripescan.triangulation.voxels import Lattice, VoxelGrid

POINTS = 2_000_000
BATCH = 20_000
CUBE_MM = 1000.0
VOXEL_MM = 10.0
# Dense: an int64 count and three float64 sums per cell.
DENSE_BYTES_PER_CELL = 8 + 3 * 8


def _sparse_seconds(batches: list[np.ndarray], bounds) -> tuple[float, VoxelGrid]:
    grid = VoxelGrid(Lattice(VOXEL_MM), bounds)
    started = time.perf_counter()
    for batch in batches:
        grid.add(batch)
    return time.perf_counter() - started, grid


def _dense_seconds(batches: list[np.ndarray]) -> tuple[float, np.ndarray, int]:
    cells = int(CUBE_MM / VOXEL_MM)
    counts = np.zeros((cells,) * 3, dtype=np.int64)
    sums = np.zeros((cells,) * 3 + (3,), dtype=np.float64)
    started = time.perf_counter()
    for batch in batches:
        inside = batch[np.all((batch >= 0.0) & (batch < CUBE_MM), axis=1)]
        i, j, k = np.floor(inside / VOXEL_MM).astype(np.int64).T
        np.add.at(counts, (i, j, k), 1)
        np.add.at(sums, (i, j, k), inside)
    return time.perf_counter() - started, counts, counts.nbytes + sums.nbytes


def _on_three_faces(rng: np.random.Generator, n: int) -> np.ndarray:
    points = rng.uniform(0.0, CUBE_MM, size=(n, 3))
    points[np.arange(n), rng.integers(0, 3, size=n)] = rng.normal(5.0, 1.0, size=n).clip(0, 9)
    return points


def run() -> list[Figure]:
    rng = np.random.default_rng(0)
    uniform = np.split(rng.uniform(0.0, CUBE_MM, size=(POINTS, 3)), POINTS // BATCH)
    surface = np.split(_on_three_faces(rng, POINTS), POINTS // BATCH)
    cube = ((0.0, 0.0, 0.0), (CUBE_MM,) * 3)
    _sparse_seconds(uniform[:1], cube)  # warm-up: first-call costs of numpy's sort and bincount
    _dense_seconds(uniform[:1])

    figures = []
    for name, batches in (("uniform", uniform), ("surface", surface)):
        sparse_s, grid = _sparse_seconds(batches, cube)
        dense_s, counts, dense_bytes = _dense_seconds(batches)
        voxels = grid.voxels()
        if not np.array_equal(counts[tuple(voxels.ijk.T)], voxels.hits) or counts.sum() != POINTS:
            raise RuntimeError(f"{name}: the sparse and the dense grid disagree on the counts")
        ns = 1e9 / POINTS
        figures.append(Figure(f"voxel_add_{name}_1m3", ns * sparse_s, "ns/point", ns * dense_s))
        figures.append(Figure(f"voxel_memory_{name}_1m3", grid.nbytes, "bytes", dense_bytes))

    room = ((0.0, 0.0, 0.0), (10_000.0, 10_000.0, CUBE_MM))
    room_cells = np.prod(np.subtract(room[1], room[0]) / VOXEL_MM)
    _, room_grid = _sparse_seconds(uniform, room)
    dense_room_bytes = float(room_cells * DENSE_BYTES_PER_CELL)
    figures.append(
        Figure("voxel_memory_uniform_100m3", room_grid.nbytes, "bytes", dense_room_bytes)
    )
    return figures


if __name__ == "__main__":
    for figure in run():
        print(figure.line())
