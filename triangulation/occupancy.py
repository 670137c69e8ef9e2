"""Occupancy evidence per voxel, kept as OctoMap keeps it: clamped log-odds from hits and misses.

Each frame is one scan from one viewpoint (its camera centre). The voxels its stripe points
fall in are hit, once per scan, adding ``hit`` to their log-odds. A voxel that holds measured
points (their centroid) is missed by every ray of the scan that passes within ``pass_mm`` of
that centroid more than ``margin_mm`` before the ray's end: light went through where the
surface was, so it is not there now; each such ray adds ``miss``. (Near its end a ray at a
slant runs within millimetres of the surface it meets, past its neighbouring voxels' points.)
A voxel that holds no point yet is missed once per scan whose rays cross it (OctoMap's rule).
A voxel both hit and missed in one scan is hit. The sum is clamped to ``clamp``; a voxel is
occupied at log-odds above 0 (probability above 0.5), free at or below.

Why rays near the centroid, not every ray that crosses the voxel: a stripe scanner sees each
surface voxel in only a few scans (the two cameras as one laser's stripe passes), and rays
that graze a surface cross the empty part of the voxels it only partly fills, at edges and
where a face curves away. Measured on the Fig. 10 session (6044 voxels, static) and on the
same path swept again after its cylinder was carried off (the 256 voxels of its top):

- every crossing a miss, counted per ray: 698 static voxels end free, 255 of the top go;
- every crossing a miss, once per scan (OctoMap): 45 static voxels end free, but only 174 of
  the top go (37 with OctoMap's upper clamp of 0.97);
- rays within 4 mm of the centroid (these defaults): 48 static voxels end free (36 of them
  true surface, at the obstacles' edges), 243 of the top go, and 846 of the 948 measured
  within 150 mm of the cylinder's axis; without the 20 mm margin, 72 static voxels end free.

On the real FabScanPi scan (a static bust from 200 turntable positions, wide and clipped
stripes) 15 of its 756 voxels (2.0 %) end free at these defaults (tests/test_import_fabscanpi).

The defaults: a hit adds 0.85 and a miss -0.41 (OctoMap's probabilities 0.7 and 0.4), and the
sum is clamped to -2.0 … 0.85 (probability 0.12 … 0.7): one scan's hit is all the evidence a
voxel keeps, so that the model follows a cell that changes. The log-odds are held densely over
a box of voxels that grows to hold every scan's points; rays are followed through that box.
Positions in mm, world frame; indices on the :class:`~triangulation.voxels.Lattice` of the
voxel grid.
"""

from __future__ import annotations

import math

import numpy as np

from stripescan.triangulation.free_space import PAD_VOXELS, trace_rays
from stripescan.triangulation.voxels import Lattice, Voxels


def log_odds(probability: float) -> float:
    """ln(p / (1 - p)) of a probability in (0, 1)."""
    return math.log(probability / (1.0 - probability))


HIT = log_odds(0.7)
MISS = log_odds(0.4)
CLAMP = (log_odds(0.12), HIT)
PASS_MM = 4.0
MARGIN_MM = 20.0
SURE_FREE = log_odds(0.25)
"""Where points once were, the log-odds at or below which :meth:`Occupancy.misses_at` calls
a voxel free: at edges, rays that skim a surface pass near its voxels' centroids and take
them just below 0, and such a voxel must not cut a GNG edge as empty space would."""


class Occupancy:
    """Clamped log-odds of occupancy on ``lattice`` (see the module docstring): ``hit`` and
    ``miss`` are added per scan, the sum kept within ``clamp`` (low, high)."""

    def __init__(
        self,
        lattice: Lattice,
        *,
        hit: float = HIT,
        miss: float = MISS,
        clamp: tuple[float, float] = CLAMP,
        pass_mm: float = PASS_MM,
        margin_mm: float = MARGIN_MM,
    ) -> None:
        if not (hit > 0 > miss and clamp[0] < 0 < clamp[1]):
            raise ValueError(
                f"occupancy: expected hit > 0 > miss and clamp low < 0 < high, got hit {hit}, "
                f"miss {miss}, clamp {clamp}"
            )
        self.lattice = lattice
        if not pass_mm > 0 or not margin_mm >= 0:
            raise ValueError(
                f"occupancy: pass_mm, margin_mm: expected a positive distance and one >= 0 (mm), "
                f"got {pass_mm} and {margin_mm}"
            )
        self.hit, self.miss, self.clamp = float(hit), float(miss), clamp
        self.pass_mm, self.margin_mm = float(pass_mm), float(margin_mm)
        self.low = np.zeros(3, np.int64)
        self.log_odds = np.zeros((0, 0, 0), np.float32)
        self.was_hit = np.zeros((0, 0, 0), bool)
        self.scans = 0

    @property
    def voxel_mm(self) -> float:
        """The lattice's voxel size, mm."""
        return self.lattice.voxel_mm

    def integrate(
        self, origin_mm: np.ndarray, points_mm: np.ndarray, measured: Voxels | None = None
    ) -> None:
        """One scan: the points (N, 3) mm one camera saw from ``origin_mm`` (N, 3) — the same
        centre repeated, or each point's own — in one frame; ``measured`` the voxels holding
        points before this scan, with their centroids."""
        points = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        origins = np.broadcast_to(np.asarray(origin_mm, dtype=np.float64), points.shape)
        if len(points) == 0:
            return
        hits = self.lattice.index(points)
        self._hold(hits.min(axis=0) - PAD_VOXELS, hits.max(axis=0) + PAD_VOXELS)
        voxel, shape = self.lattice.voxel_mm, self.log_odds.shape
        corner = np.asarray(self.lattice.origin_mm) + self.low * voxel
        centroids = np.full((*shape, 3), np.nan)
        if measured is not None and len(measured):
            local = measured.ijk - self.low
            inside = np.all((local >= 0) & (local < shape), axis=1)
            centroids[tuple(local[inside].T)] = (measured.centroid_mm[inside] - corner) / voxel
        crossings = np.zeros(shape, np.int32)
        passes = np.zeros(shape, np.int32)
        trace_rays(
            (origins - corner) / voxel,
            (points - corner) / voxel,
            crossings,
            centroids,
            self.pass_mm / voxel,
            self.margin_mm / voxel,
            passes,
        )
        misses = np.where(np.isnan(centroids[..., 0]), crossings > 0, passes)
        update = self.miss * misses.astype(np.float32)
        local = tuple((hits - self.low).T)
        update[local] = self.hit
        self.was_hit[local] = True
        self.log_odds += update
        np.clip(self.log_odds, *self.clamp, out=self.log_odds)
        self.scans += 1

    def at(self, ijk: np.ndarray) -> np.ndarray:
        """The (M,) log-odds of the voxels ``ijk`` (M, 3); 0 (unknown) outside the box."""
        local = np.asarray(ijk, dtype=np.int64).reshape(-1, 3) - self.low
        inside = np.all((local >= 0) & (local < self.log_odds.shape), axis=1)
        values = np.zeros(len(local), np.float32)
        values[inside] = self.log_odds[tuple(local[inside].T)]
        return values

    def occupied(self, ijk: np.ndarray) -> np.ndarray:
        """(M,) whether each voxel ``ijk`` (M, 3) is occupied (log-odds above 0); a voxel
        outside the box is unknown (0), so not."""
        return self.at(ijk) > 0

    def misses_at(self, points_mm: np.ndarray) -> np.ndarray:
        """(N,) 1 where the voxel of a point (N, 3) mm is free, else 0: the crossings
        :mod:`modeling.graph_objects` cuts edges on. Free is log-odds below 0 where no point
        ever was, and at or below :data:`SURE_FREE` where points were."""
        ijk = self.lattice.index(points_mm)
        values = self.at(ijk)
        local = ijk - self.low
        inside = np.all((local >= 0) & (local < self.log_odds.shape), axis=1)
        was_hit = np.zeros(len(ijk), bool)
        was_hit[inside] = self.was_hit[tuple(local[inside].T)]
        free = np.where(was_hit, values <= np.float32(SURE_FREE), values < 0)
        return free.astype(np.int32)

    def _hold(self, low: np.ndarray, high: np.ndarray) -> None:
        """Grow the box to hold voxels ``low`` … ``high`` (inclusive), keeping its values."""
        if self.log_odds.size:
            old_high = self.low + np.array(self.log_odds.shape) - 1
            if np.all(low >= self.low) and np.all(high <= old_high):
                return
            low, high = np.minimum(low, self.low), np.maximum(high, old_high)
        shape = tuple((high + 1 - low).tolist())
        grown, hit = np.zeros(shape, np.float32), np.zeros(shape, bool)
        if self.log_odds.size:
            at = self.low - low
            end = at + np.array(self.log_odds.shape)
            grown[at[0] : end[0], at[1] : end[1], at[2] : end[2]] = self.log_odds
            hit[at[0] : end[0], at[1] : end[1], at[2] : end[2]] = self.was_hit
        self.low, self.log_odds, self.was_hit = np.asarray(low, np.int64), grown, hit
