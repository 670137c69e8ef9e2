"""Growing Neural Gas speed: signals per second of the compiled loop on a grown 250-node
graph, the paper's largest node count, on surface-like 3D points."""

from __future__ import annotations

import time

import numpy as np

from benchmarks.figures import Figure
from modeling.gng import GrowingNeuralGas

SIGNALS = 1_000_000


def run() -> list[Figure]:
    rng = np.random.default_rng(0)
    # Points on three faces of a 300 mm cube: a surface, like the voxels GNG models.
    points = rng.uniform(0.0, 300.0, size=(50_000, 3))
    points[np.arange(len(points)), rng.integers(0, 3, len(points))] = 0.0
    gng = GrowingNeuralGas(max_nodes=250, random_state=0).fit(points)
    gng.partial_fit(points, n_signals=1_000)  # compiled and cached before timing
    started = time.perf_counter()
    gng.partial_fit(points, n_signals=SIGNALS)
    seconds = time.perf_counter() - started
    return [Figure("gng_signals_per_s_250_nodes", SIGNALS / seconds, "signals/s")]
