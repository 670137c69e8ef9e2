"""Synthetic laser-stripe frames with known sub-pixel centres, for the stripe tests and benchmark.

A stripe is a straight line with a Gaussian profile across it (sigma, px; peak ``amplitude_dn``
DN above the background), integrated over each pixel: exactly (with erf) along the row, and by
eight sub-rows, placed symmetrically, down it. Its true centre on row v is therefore
``centre_px + slope * v`` (px, pixel k's centre is k.0). Noise is Gaussian with a Poisson-like
variance, gain × value + read², the gain chosen so that the laser frame's noise at the
stripe's peak is ``amplitude_dn / snr``; the ambient frame gets the same noise model. Or the
noise is white of a fixed ``noise_dn`` in both frames. Frames are rounded and clipped to uint8.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

_SUB_ROWS = (np.arange(8) + 0.5) / 8 - 0.5  # offsets (px) of the sub-rows within a row


@dataclass(frozen=True)
class SyntheticStripe:
    """A uint8 laser frame, its ambient frame and the true centre (px) on each row."""

    laser: np.ndarray
    ambient: np.ndarray
    truth: np.ndarray


def render_stripe(
    shape: tuple[int, int],
    centre_px: float,
    sigma_px: float,
    amplitude_dn: float,
    *,
    slope: float = 0.0,
    background_dn: float = 10.0,
    snr: float | None = None,
    read_noise_dn: float = 0.5,
    noise_dn: float | None = None,
    seed: int = 0,
) -> SyntheticStripe:
    """A stripe running down an H×W frame, ``slope`` px of column per row; ``snr`` and
    ``noise_dn`` None is noiseless. ``sigma_px`` is across the line, so a row sees
    sigma × sqrt(1 + slope²)."""
    height, width = shape
    truth = centre_px + slope * np.arange(height)
    sigma_row = sigma_px * np.hypot(1.0, slope)
    edges = np.arange(width + 1) - 0.5
    profile = np.zeros(shape)
    for dy in _SUB_ROWS:  # eight whole-image passes, one per sub-row
        profile += np.diff(ndtr((edges - (truth + slope * dy)[:, None]) / sigma_row), axis=1)
    signal = amplitude_dn * sigma_row * np.sqrt(2 * np.pi) / len(_SUB_ROWS) * profile

    laser = background_dn + signal
    ambient = np.full(shape, float(background_dn))
    if noise_dn is not None:
        rng = np.random.default_rng(seed)
        for frame in (laser, ambient):
            frame += noise_dn * rng.standard_normal(shape)
    if snr is not None:
        rng = np.random.default_rng(seed)
        gain = max((amplitude_dn / snr) ** 2 - read_noise_dn**2, 0.0) / (
            amplitude_dn + background_dn
        )
        for frame in (laser, ambient):
            frame += np.sqrt(gain * frame + read_noise_dn**2) * rng.standard_normal(shape)
    return SyntheticStripe(_to_uint8(laser), _to_uint8(ambient), truth)


def sweep_frames(
    sigmas_px: tuple[float, ...],
    amplitudes_dn: tuple[float, ...],
    snr: float | None,
    *,
    height: int = 200,
    width: int = 48,
    seed: int = 0,
) -> list[tuple[float, float, SyntheticStripe]]:
    """(sigma, amplitude, frame) for each pair: a near-vertical stripe whose centre moves by
    one pixel over the frame's height, so that its rows sweep sub-pixel offsets [0, 1) evenly."""
    frames = []
    for i, sigma in enumerate(sigmas_px):
        for j, amplitude in enumerate(amplitudes_dn):
            start = width / 2 - 0.5 + 0.37 * (i + j)  # the sweep starts at different phases
            frame = render_stripe(
                (height, width),
                start,
                sigma,
                amplitude,
                slope=1.0 / height,
                snr=snr,
                seed=seed + 1000 * i + j,
            )
            frames.append((sigma, amplitude, frame))
    return frames


def _to_uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)
