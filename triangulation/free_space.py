"""Space the cameras saw empty: how many camera rays crossed each voxel on their way to a point.

A stripe point is where a camera's pixel ray met a surface, so the ray from the camera centre
to the point crossed empty space (OctoMap's "miss"). :meth:`FreeSpace.carve` walks every ray
through the voxels of the lattice (Amanatides–Woo traversal) and counts, per voxel, the rays
that crossed it without ending in it. A voxel no ray crossed is unknown — hidden behind a
surface or never in view — not free. Counts, not clamped log-odds: the same rays in any order
give the same counts.

The counts are held densely over a box of voxels: the points' own extent padded by
``pad_voxels``, since only the space among the measured points is asked about (by the GNG's
edges, :mod:`modeling.graph_objects`). Rays are clipped to that box. Positions in mm, world
frame; indices on the :class:`~triangulation.voxels.Lattice` of the voxel grid.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from stripescan.triangulation.ply import read_ply_fields, write_points_ply
from stripescan.triangulation.voxels import Lattice

FREE_SPACE_PLY = "free-space.ply"
"""The file name a triangulation's free space is written under, beside its voxels."""
PAD_VOXELS = 2
"""Voxels of margin around the points' extent in which rays are followed."""


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """Ray crossings per voxel over a box of voxels of ``lattice``: ``misses`` (nx, ny, nz)
    int32, its element [a, b, c] the voxel of index ``low + (a, b, c)``."""

    lattice: Lattice
    low: np.ndarray
    misses: np.ndarray

    @classmethod
    def carve(
        cls,
        origins_mm: np.ndarray,
        points_mm: np.ndarray,
        lattice: Lattice,
        *,
        pad_voxels: int = PAD_VOXELS,
        within: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> FreeSpace:
        """Count the voxels crossed by the rays from ``origins_mm`` (N, 3) — each point's
        camera centre — to ``points_mm`` (N, 3), both world frame, mm; the voxel a ray ends in
        is not crossed. The box is the points' voxels padded by ``pad_voxels``, grown to hold
        the box ``within`` (low, high voxel indices, inclusive) when given."""
        origins = _as_rays(origins_mm, "origins_mm")
        points = _as_rays(points_mm, "points_mm")
        if origins.shape != points.shape:
            raise ValueError(
                f"origins_mm and points_mm: expected one origin per point, got "
                f"{len(origins)} and {len(points)}"
            )
        if len(points) == 0:
            return cls(lattice, np.zeros(3, np.int64), np.zeros((0, 0, 0), np.int32))
        ijk = lattice.index(points)
        low = ijk.min(axis=0) - pad_voxels
        high = ijk.max(axis=0) + pad_voxels
        if within is not None:
            low, high = np.minimum(low, within[0]), np.maximum(high, within[1])
        shape = high + 1 - low
        misses = np.zeros(tuple(shape.tolist()), np.int32)
        corner = np.asarray(lattice.origin_mm) + low * lattice.voxel_mm
        trace_rays(
            (origins - corner) / lattice.voxel_mm,
            (points - corner) / lattice.voxel_mm,
            misses,
            NO_CENTROIDS,
            0.0,
            0.0,
            NO_PASSES,
        )
        return cls(lattice, low, misses)

    @property
    def voxel_mm(self) -> float:
        """The lattice's voxel size, mm."""
        return self.lattice.voxel_mm

    def misses_at(self, points_mm: np.ndarray) -> np.ndarray:
        """The (N,) ray crossings of the voxels holding ``points_mm`` (N, 3), 0 outside the box."""
        ijk = self.lattice.index(points_mm) - self.low
        inside = np.all((ijk >= 0) & (ijk < self.misses.shape), axis=1)
        counts = np.zeros(len(ijk), np.int32)
        counts[inside] = self.misses[tuple(ijk[inside].T)]
        return counts

    def crossed(self) -> tuple[np.ndarray, np.ndarray]:
        """The voxels some ray crossed: their (M, 3) int64 indices in (i, j, k) order and
        their (M,) crossings."""
        local = np.argwhere(self.misses > 0)
        return local + self.low, self.misses[tuple(local.T)]

    @classmethod
    def from_crossed(cls, ijk: np.ndarray, misses: np.ndarray, lattice: Lattice) -> FreeSpace:
        """The free space whose crossed voxels are ``ijk`` (M, 3) with ``misses`` (M,)."""
        ijk = np.asarray(ijk, dtype=np.int64).reshape(-1, 3)
        if len(ijk) == 0:
            return cls(lattice, np.zeros(3, np.int64), np.zeros((0, 0, 0), np.int32))
        low = ijk.min(axis=0)
        grid = np.zeros(tuple((ijk.max(axis=0) + 1 - low).tolist()), np.int32)
        grid[tuple((ijk - low).T)] = misses
        return cls(lattice, low, grid)


def write_free_space_ply(path: str | os.PathLike, free_space: FreeSpace) -> bool:
    """Write one vertex per crossed voxel, at its centre (world, mm), with the fields ``i``,
    ``j``, ``k`` and ``misses`` (int32); returns False, writing nothing, when no ray crossed
    a voxel (Open3D writes no empty cloud)."""
    ijk, misses = free_space.crossed()
    if len(ijk) == 0:
        return False
    fields = {"i": ijk[:, 0], "j": ijk[:, 1], "k": ijk[:, 2], "misses": misses}
    write_points_ply(path, free_space.lattice.centres(ijk), fields)
    return True


def read_free_space_ply(path: str | os.PathLike, voxel_mm: float) -> FreeSpace:
    """The free space of a PLY file of :func:`write_free_space_ply` with ``voxel_mm`` voxels;
    ValueError naming the file and the field when a field is missing or the centres do not
    lie on one lattice of that voxel size."""
    path = Path(path)
    centres, fields = read_ply_fields(path)
    for name in ("i", "j", "k", "misses"):
        if name not in fields:
            raise ValueError(f"{path}: field {name!r}: expected it (a free-space file), got none")
    ijk = np.stack([fields["i"], fields["j"], fields["k"]], axis=1).astype(np.int64)
    origins = centres - (ijk + 0.5) * voxel_mm
    origin = origins.mean(axis=0)
    if np.abs(origins - origin).max() > 1e-6 * max(voxel_mm, 1.0):
        raise ValueError(
            f"{path}: fields i, j, k: expected the voxel indices of the centres on one lattice "
            f"of {voxel_mm} mm voxels, got centres that disagree with them"
        )
    misses = fields["misses"].astype(np.int32)
    if np.any(misses <= 0):
        raise ValueError(
            f"{path}: field 'misses': expected positive ray counts, got {misses.min()}"
        )
    lattice = Lattice(voxel_mm, tuple(np.round(origin, 9).tolist()))
    return FreeSpace.from_crossed(ijk, misses, lattice)


def _as_rays(values: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3 or not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: expected finite (N, 3) positions in mm, got shape {array.shape}")
    return array


NO_CENTROIDS = np.zeros((0, 0, 0, 3))
NO_PASSES = np.zeros((0, 0, 0), np.int32)


@njit(cache=True)
def trace_rays(
    origins: np.ndarray,
    ends: np.ndarray,
    misses: np.ndarray,
    centroids: np.ndarray,
    radius: float,
    margin: float,
    passes: np.ndarray,
) -> None:
    """Add one to ``misses`` at each voxel the segment origins[r] → ends[r] crosses before the
    voxel it ends in; positions in voxel units from the box's low corner, the segment clipped
    to the box [0, shape).

    With ``centroids`` (nx, ny, nz, 3; nan where a voxel holds no point; zero-size for none),
    also add one to ``passes`` at each crossed voxel whose centroid the segment passes within
    ``radius`` of, more than ``margin`` before its end: a ray through where a measured point
    was."""
    shape = misses.shape
    tested = centroids.shape[0] > 0
    for r in range(len(ends)):
        o = origins[r]
        d = ends[r] - o
        length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        t0, t1 = 0.0, 1.0
        for a in range(3):
            if d[a] == 0.0:
                if o[a] < 0.0 or o[a] >= shape[a]:
                    t0, t1 = 1.0, 0.0
            else:
                ta, tb = -o[a] / d[a], (shape[a] - o[a]) / d[a]
                t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if t0 >= t1 or length == 0.0:
            continue
        cell = np.empty(3, np.int64)
        last = np.empty(3, np.int64)
        step = np.zeros(3, np.int64)
        t_next = np.full(3, np.inf)
        t_delta = np.full(3, np.inf)
        for a in range(3):
            # The entry point can round onto the far face; the cell is clamped into the box.
            cell[a] = min(max(int(np.floor(o[a] + d[a] * t0)), 0), shape[a] - 1)
            last[a] = int(np.floor(ends[r][a]))
            if d[a] > 0.0:
                step[a] = 1
                t_next[a] = (cell[a] + 1 - o[a]) / d[a]
                t_delta[a] = 1.0 / d[a]
            elif d[a] < 0.0:
                step[a] = -1
                t_next[a] = (cell[a] - o[a]) / d[a]
                t_delta[a] = -1.0 / d[a]
        while cell[0] != last[0] or cell[1] != last[1] or cell[2] != last[2]:
            misses[cell[0], cell[1], cell[2]] += 1
            if tested and _passes_near(
                centroids[cell[0], cell[1], cell[2]], o, d, length - margin, radius
            ):
                passes[cell[0], cell[1], cell[2]] += 1
            a = np.argmin(t_next)
            if t_next[a] >= t1:
                break
            cell[a] += step[a]
            if cell[a] < 0 or cell[a] >= shape[a]:
                break
            t_next[a] += t_delta[a]


@njit(cache=True)
def _passes_near(
    centroid: np.ndarray, o: np.ndarray, d: np.ndarray, reach: float, radius: float
) -> bool:
    """Whether the ray from ``o`` along ``d`` passes within ``radius`` of ``centroid`` (nan:
    no point there) less than ``reach`` along it."""
    if np.isnan(centroid[0]):
        return False
    c = centroid - o
    along = (c[0] * d[0] + c[1] * d[1] + c[2] * d[2]) / np.sqrt(
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    )
    if along >= reach:
        return False
    square = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] - along * along
    return square < radius * radius
