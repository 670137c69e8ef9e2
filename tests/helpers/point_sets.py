"""Point sets with known shape for the modelling tests (mm)."""

from __future__ import annotations

import numpy as np


def cube_surface(
    n: int,
    size_mm: float = 100.0,
    corner_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
) -> np.ndarray:
    """``n`` points (n, 3) uniform on the six faces of a cube of ``size_mm`` whose lowest corner
    is ``corner_mm``, drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, size_mm, (n, 3))
    points[np.arange(n), rng.integers(0, 3, n)] = size_mm * rng.integers(0, 2, n)
    return points + corner_mm
