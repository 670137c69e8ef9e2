"""World points (mm) into a sparse grid of voxels on one fixed lattice, and scores of voxel sets.

The lattice is fixed in the world frame — voxel (i, j, k) spans ``origin + [i, i + 1) * size``
on x, likewise on y and z — so scans of different sessions land in the same voxels and grids
merge. The paper's default is 10 mm voxels over the cube (0, 0, 0)–(1000, 1000, 1000) mm: 100
cells a side. A :class:`VoxelGrid` holds only occupied voxels: their packed indices, sorted,
with a hit count and the float64 sum of the points in each, so memory follows the occupied
voxels, not the volume of the bounds, and each centroid keeps sub-voxel accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]

# i, j and k are packed into one int64 key, 21 bits each, offset to be non-negative, so that
# the order of keys is the lexicographic order of (i, j, k).
_BITS = 21
INDEX_MIN = -(2 ** (_BITS - 1))
"""The lowest voxel index a grid holds on any axis (−1,048,576: −10.5 km at 10 mm)."""
INDEX_MAX = 2 ** (_BITS - 1) - 1
"""The highest voxel index a grid holds on any axis (1,048,575)."""
_MASK = 2**_BITS - 1


@dataclass(frozen=True)
class Lattice:
    """Cubic voxels of ``voxel_mm`` a side with a corner at ``origin_mm`` (world frame, mm)."""

    voxel_mm: float = 10.0
    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        voxel = float(self.voxel_mm)
        if not (np.isfinite(voxel) and voxel > 0):
            raise ValueError(f"voxel_mm must be a positive number of mm, got {self.voxel_mm!r}")
        origin = tuple(float(c) for c in self.origin_mm)
        if len(origin) != 3 or not np.all(np.isfinite(origin)):
            raise ValueError(f"origin_mm must be three finite mm, got {self.origin_mm!r}")
        # Normalised so that lattices built from lists or ints compare (and hash) equal.
        object.__setattr__(self, "voxel_mm", voxel)
        object.__setattr__(self, "origin_mm", origin)

    def index(self, points_mm: np.ndarray) -> np.ndarray:
        """The (N, 3) int64 voxel indices floor((p − origin) / voxel_mm) of world points
        (N, 3) in mm; a point on a face between two voxels belongs to the upper one (a point
        within float rounding of a face counts as on it: p − origin is rounded first)."""
        scaled = np.floor((_as_points(points_mm) - self.origin_mm) / self.voxel_mm)
        # Casting inf, nan or anything beyond int64 to int64 gives garbage, not an error.
        if not np.all(np.abs(scaled) < 2.0**62):
            raise ValueError("points must be finite and within ±2⁶² voxels of the origin")
        return scaled.astype(np.int64)

    def centres(self, ijk: np.ndarray) -> np.ndarray:
        """The (N, 3) float64 centres in mm (world frame) of voxels (N, 3) ``ijk``."""
        ijk = np.asarray(ijk)
        if ijk.ndim != 2 or ijk.shape[1] != 3:
            raise ValueError(f"voxel indices must be (N, 3), got shape {ijk.shape}")
        return np.asarray(self.origin_mm) + (ijk + 0.5) * self.voxel_mm


@dataclass(frozen=True, eq=False)
class Voxels:
    """Occupied voxels of one lattice, sorted by (i, j, k): their (M, 3) int64 indices, (M,)
    int64 hit counts, and (M, 3) float64 centroids, the mean of their points (world, mm)."""

    ijk: np.ndarray
    hits: np.ndarray
    centroid_mm: np.ndarray
    lattice: Lattice

    def __post_init__(self) -> None:
        m = len(self.ijk)
        if self.ijk.shape != (m, 3) or self.hits.shape != (m,) or self.centroid_mm.shape != (m, 3):
            raise ValueError(
                f"voxels need ijk (M, 3), hits (M,) and centroid_mm (M, 3); got "
                f"{self.ijk.shape}, {self.hits.shape} and {self.centroid_mm.shape}"
            )

    @property
    def centres_mm(self) -> np.ndarray:
        """The (M, 3) centres of the voxels in mm (world frame)."""
        return self.lattice.centres(self.ijk)

    def __len__(self) -> int:
        return len(self.ijk)


class VoxelGrid:
    """Sparse accumulation of world points (mm) into voxels of one fixed lattice: per voxel
    the hit count and the sum of positions (so the centroid keeps sub-voxel accuracy).
    Memory in proportion to occupied voxels: 40 bytes each.

    ``bounds_mm`` is (low, high) in mm, world frame: points outside [low, high) on any axis
    are not accumulated and are counted in :attr:`outside`; ``None`` accepts any point whose
    voxel indices lie in [:data:`INDEX_MIN`, :data:`INDEX_MAX`] and refuses a batch with any
    other. Adding points in any split or order gives the same hit counts exactly, and the same
    centroids to float rounding.
    """

    def __init__(
        self,
        lattice: Lattice = Lattice(),
        bounds_mm: Bounds | None = ((0.0, 0.0, 0.0), (1000.0, 1000.0, 1000.0)),
    ) -> None:
        self.lattice = lattice
        self.bounds_mm = None if bounds_mm is None else _checked_bounds(lattice, bounds_mm)
        # Voxels first seen recently wait in a small table, so that a batch with a few new
        # voxels copies that one, not every voxel of the grid; the two never share a key.
        self._settled = _Table.empty()
        self._recent = _Table.empty()
        self._points = 0
        self._outside = 0

    @classmethod
    def from_points(
        cls,
        points_mm: np.ndarray,
        lattice: Lattice = Lattice(),
        bounds_mm: Bounds | None = ((0.0, 0.0, 0.0), (1000.0, 1000.0, 1000.0)),
    ) -> VoxelGrid:
        """A grid holding world points (N, 3) in mm."""
        grid = cls(lattice, bounds_mm)
        grid.add(points_mm)
        return grid

    def add(self, points_mm: np.ndarray) -> int:
        """Accumulate world points (N, 3) in mm; returns how many fell inside the bounds.

        A batch with a nan coordinate, or (unbounded grid) a point beyond the index range, is
        refused whole with ValueError and changes nothing.
        """
        points = _as_points(points_mm)
        if np.isnan(points).any():
            raise ValueError(f"{int(np.isnan(points).any(axis=1).sum())} points have nan")
        total = len(points)
        points = points[self.inside(points)]
        keys = _pack(self.lattice.index(points))
        unique, which = np.unique(keys, return_inverse=True)
        hits = np.bincount(which, minlength=len(unique))
        sums = np.stack(
            [np.bincount(which, weights=points[:, a], minlength=len(unique)) for a in range(3)],
            axis=1,
        )
        self._accumulate(_Table(unique, hits, sums))
        self._points += len(points)
        self._outside += total - len(points)
        return len(points)

    def inside(self, points_mm: np.ndarray) -> np.ndarray:
        """(N,) which of the points (N, 3) mm the bounds accept: in [low, high) on every axis,
        all of them when the grid is unbounded."""
        points = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        if self.bounds_mm is None:
            return np.ones(len(points), dtype=bool)
        low, high = self.bounds_mm
        return np.all((points >= low) & (points < high), axis=1)

    def merge(self, other: VoxelGrid) -> None:
        """Add ``other``'s voxels here: the result is this grid as if it had been given
        ``other``'s points too. Both grids need the same lattice and the same bounds (with
        other bounds, ``other``'s refused points might have been accepted here)."""
        if other.lattice != self.lattice:
            raise ValueError(f"cannot merge grids on lattices {other.lattice} and {self.lattice}")
        if other.bounds_mm != self.bounds_mm:
            raise ValueError(
                f"cannot merge grids with bounds {other.bounds_mm} and {self.bounds_mm} (mm)"
            )
        points, outside = other._points, other._outside
        for table in (other._settled, other._recent):
            # Merging a grid into itself must not read a table while adding into it.
            self._accumulate(table.copy() if other is self else table)
        self._points += points
        self._outside += outside

    def voxels(self, min_hits: int = 1) -> Voxels:
        """The voxels with at least ``min_hits`` hits (a higher one rejects sparse noise),
        sorted by (i, j, k)."""
        if min_hits < 1:
            raise ValueError(f"min_hits must be at least 1, got {min_hits}")
        self._settle()
        table = self._settled
        keep = table.hits >= min_hits
        hits = table.hits[keep]
        return Voxels(
            ijk=_unpack(table.keys[keep]),
            hits=hits,
            centroid_mm=table.sums[keep] / hits[:, None],
            lattice=self.lattice,
        )

    def discard(self, ijk: np.ndarray) -> int:
        """Forget the voxels ``ijk`` (M, 3) — their hits and positions — as if none of their
        points had come (a voxel seen empty since); returns how many were held."""
        self._settle()
        table = self._settled
        drop = np.isin(table.keys, _pack(np.asarray(ijk, dtype=np.int64).reshape(-1, 3)))
        self._points -= int(table.hits[drop].sum())
        keep = ~drop
        self._settled = _Table(table.keys[keep], table.hits[keep], table.sums[keep])
        return int(np.count_nonzero(drop))

    @property
    def points(self) -> int:
        """How many points have been accumulated (inside the bounds)."""
        return self._points

    @property
    def outside(self) -> int:
        """How many points the bounds have refused."""
        return self._outside

    @property
    def nbytes(self) -> int:
        """The bytes the grid's arrays hold: 40 per occupied voxel."""
        return self._settled.nbytes + self._recent.nbytes

    def __len__(self) -> int:
        """The number of voxels with at least one hit."""
        return len(self._settled) + len(self._recent)

    def _accumulate(self, batch: _Table) -> None:
        batch = self._settled.add_known(batch)
        self._recent = self._recent.inserted(self._recent.add_known(batch))
        # Settling copies the whole grid; waiting till the recent voxels are an eighth of it
        # amortises that to about nine copies per voxel over a grid's life.
        if len(self._recent) > len(self._settled) // 8:
            self._settle()

    def _settle(self) -> None:
        self._settled = self._settled.inserted(self._recent)
        self._recent = _Table.empty()


@dataclass(frozen=True, eq=False)
class _Table:
    """Sorted unique voxel keys with each one's hit count and float64 sum of positions."""

    keys: np.ndarray
    hits: np.ndarray
    sums: np.ndarray

    @classmethod
    def empty(cls) -> _Table:
        return cls(np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 3), np.float64))

    def __len__(self) -> int:
        return len(self.keys)

    @property
    def nbytes(self) -> int:
        return self.keys.nbytes + self.hits.nbytes + self.sums.nbytes

    def copy(self) -> _Table:
        return _Table(self.keys.copy(), self.hits.copy(), self.sums.copy())

    def add_known(self, other: _Table) -> _Table:
        """Add ``other``'s voxels that are here in place; returns the rest of ``other``."""
        at = np.searchsorted(self.keys, other.keys)
        known = at < len(self.keys)
        known[known] = self.keys[at[known]] == other.keys[known]
        # Keys are unique, so each known voxel's slot appears once and += cannot lose a hit.
        self.hits[at[known]] += other.hits[known]
        self.sums[at[known]] += other.sums[known]
        rest = ~known
        return _Table(other.keys[rest], other.hits[rest], other.sums[rest])

    def inserted(self, other: _Table) -> _Table:
        """This table and ``other``, which has none of its keys, as one sorted table."""
        if not len(other):
            return self
        at = np.searchsorted(self.keys, other.keys)
        return _Table(
            np.insert(self.keys, at, other.keys),
            np.insert(self.hits, at, other.hits),
            np.insert(self.sums, at, other.sums, axis=0),
        )


@dataclass(frozen=True)
class VoxelScore:
    """How a found set of voxels matches the true set: counts, and precision, recall and
    intersection over union (nan where the denominator is zero)."""

    true_positive: int
    false_positive: int
    false_negative: int

    @property
    def precision(self) -> float:
        """The fraction of found voxels that are true."""
        return _ratio(self.true_positive, self.true_positive + self.false_positive)

    @property
    def recall(self) -> float:
        """The fraction of true voxels that were found."""
        return _ratio(self.true_positive, self.true_positive + self.false_negative)

    @property
    def iou(self) -> float:
        """|found ∩ truth| / |found ∪ truth|."""
        return _ratio(
            self.true_positive, self.true_positive + self.false_positive + self.false_negative
        )


def compare_voxels(found: np.ndarray, truth: np.ndarray) -> VoxelScore:
    """Score the set of voxel indices ``found`` (M, 3) against ``truth`` (K, 3), both on
    one lattice; repeated rows count once."""
    found_keys = np.unique(_pack(np.asarray(found, dtype=np.int64)))
    true_keys = np.unique(_pack(np.asarray(truth, dtype=np.int64)))
    both = len(np.intersect1d(found_keys, true_keys, assume_unique=True))
    return VoxelScore(both, len(found_keys) - both, len(true_keys) - both)


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator else float("nan")


def _as_points(points_mm: np.ndarray) -> np.ndarray:
    points = np.asarray(points_mm, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (N, 3) in mm, got shape {points.shape}")
    return points


def _pack(ijk: np.ndarray) -> np.ndarray:
    """(N, 3) int64 voxel indices to (N,) int64 keys that sort as (i, j, k) do."""
    if ijk.ndim != 2 or ijk.shape[1] != 3:
        raise ValueError(f"voxel indices must be (N, 3), got shape {ijk.shape}")
    if len(ijk) and (ijk.min() < INDEX_MIN or ijk.max() > INDEX_MAX):
        raise ValueError(
            f"voxel indices from {ijk.min()} to {ijk.max()} are beyond the supported range "
            f"[{INDEX_MIN}, {INDEX_MAX}] on each axis"
        )
    shifted = ijk - INDEX_MIN
    return (shifted[:, 0] << 2 * _BITS) | (shifted[:, 1] << _BITS) | shifted[:, 2]


def _unpack(keys: np.ndarray) -> np.ndarray:
    shifted = np.stack([keys >> 2 * _BITS, (keys >> _BITS) & _MASK, keys & _MASK], axis=1)
    return shifted + INDEX_MIN


def _checked_bounds(lattice: Lattice, bounds_mm: Bounds) -> Bounds:
    low, high = (tuple(float(c) for c in corner) for corner in bounds_mm)
    if len(low) != 3 or len(high) != 3 or not np.all(np.less(low, high)):
        raise ValueError(f"bounds_mm must be (low, high) with low < high on x, y, z: {bounds_mm}")
    # Indices grow with position, so the corners' indices bound every accepted point's.
    try:
        _pack(lattice.index(np.array([low, high])))
    except ValueError as error:
        raise ValueError(f"bounds_mm {bounds_mm} on {lattice}: {error}") from None
    return low, high
