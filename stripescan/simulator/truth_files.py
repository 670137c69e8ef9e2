"""The truth a simulated session carries, read back for scoring: true stripe centres and
points, and the true voxels (see docs/simulator.md for the files)."""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stripescan.simulator.record import STRIPES_FILE, VOXELS_FILE


@dataclass(frozen=True, eq=False)
class TrueStripes:
    """True stripe centres: per centre the frame's seq, the laser, the image row, the
    sub-pixel column (px) and the world point (mm). A row can hold several of one laser where
    the stripe crosses an edge, and one per laser in a frame with every laser on."""

    seq: np.ndarray
    laser: np.ndarray
    row: np.ndarray
    col: np.ndarray
    points_mm: np.ndarray

    def single(self) -> dict[tuple[int, int, int], int]:
        """(seq, laser, row) → index, for the rows that hold exactly one true centre of that
        laser."""
        keys = np.column_stack((self.seq, self.laser, self.row))
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        alone = np.flatnonzero(counts[inverse.ravel()] == 1)
        return {(int(self.seq[i]), int(self.laser[i]), int(self.row[i])): int(i) for i in alone}


def read_true_stripes(truth_dir: str | Path) -> TrueStripes:
    """truth/stripes.csv.gz of a simulated session."""
    with gzip.open(Path(truth_dir) / STRIPES_FILE, "rt", encoding="utf-8") as handle:
        header = handle.readline().strip().split(",")
        columns = _columns(header, "seq laser row col x y z")
        table = np.loadtxt(handle, delimiter=",", usecols=columns).reshape(-1, 7)
    return TrueStripes(
        seq=table[:, 0].astype(np.int64),
        laser=table[:, 1].astype(np.int64),
        row=table[:, 2].astype(np.int64),
        col=table[:, 3],
        points_mm=table[:, 4:7],
    )


def read_true_voxels(truth_dir: str | Path) -> np.ndarray:
    """The (i, j, k) of every voxel truth/voxels.csv says holds a true stripe point."""
    path = Path(truth_dir) / VOXELS_FILE
    with open(path, encoding="utf-8") as handle:
        header = handle.readline().strip().split(",")
        ijk = np.loadtxt(handle, delimiter=",", usecols=_columns(header, "i j k"), dtype=np.int64)
    return ijk.reshape(-1, 3)


def _columns(header: list[str], names: str) -> tuple[int, ...]:
    return tuple(header.index(name) for name in names.split())


def match_to_truth(
    seq: np.ndarray, laser: np.ndarray, row: np.ndarray, truth: TrueStripes
) -> tuple[np.ndarray, np.ndarray]:
    """For measured centres given by frame seq, laser and image row: which have a single true
    centre of their laser on their row (bool mask, (N,)), and its index into ``truth`` for
    those (M,)."""
    single = truth.single()
    keys = zip(seq.tolist(), laser.tolist(), row.tolist(), strict=True)
    index = np.array([single.get(key, -1) for key in keys], dtype=np.int64)
    matched = index >= 0
    return matched, index[matched]
