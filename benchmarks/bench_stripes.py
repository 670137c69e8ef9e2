"""Stripe extraction: speed on 640x480 frames on one core, and accuracy per method.

Speed: each method on the bundled Fig. 10 session's laser frames (laser and ambient frame in,
Stripe out), with the process pinned to one CPU and OpenCV on one thread, in frames per second
(the median of three passes over every frame). The baseline is the strongest fair version of
the open-source scanners' extractor, written the way Horus (Ciclop) does it, vectorised as it
is: the difference, ``THRESH_TOZERO`` at our own floor (``min_peak_dn``), each row masked to
±``window_px`` round its brightest pixel, and the centre of mass of what is left, on the same
frames. It validates nothing (no noise threshold, width, ambiguity, clipping or segment test).

Accuracy: against the simulator's true centres on the same session (rows with exactly one true
centre: RMS and bias over centres within 1 px of it, the valid fraction, and the centres more
than 1 px from every true centre of their row), on synthetic pixel-integrated Gaussian stripes
(sigma 0.8-3 px, 60-200 DN, sub-pixel offsets [0, 1)) at three peak SNRs, and on real FabScanPi
frames where there is no truth: the residual of the centres on the board to a smooth curve
(median and worst frame).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial

import cv2
import numpy as np

from benchmarks.figures import Figure
from stripescan.drivers.session import SessionReader
from stripescan.triangulation.stripes import METHODS, StripeSettings, extract_stripe
from tests.conftest import SESSIONS
from tests.helpers.fabscan import FABSCAN, FABSCAN_OFF_BOARD, fabscan_frames
from tests.helpers.stripe_scores import (
    AMPLITUDES_DN,
    NARROW_PX,
    WIDE_PX,
    curve_residual,
    fixture_frames,
    fixture_scores,
    sweep_errors,
)
from tests.helpers.synthetic_stripes import sweep_frames

SNRS = (100.0, 40.0, 15.0)  # peak signal over noise: low, moderate, high noise
BASELINE_THRESHOLD_DN = StripeSettings().min_peak_dn  # the extractor's own floor
BASELINE_WINDOW_PX = StripeSettings().window_px  # and its com window


def _horus_com(laser: np.ndarray, ambient: np.ndarray) -> np.ndarray:
    """The baseline: per row, the centre of mass (px) of the thresholded difference within
    ±BASELINE_WINDOW_PX of the row's brightest pixel; nan on a row with nothing above it."""
    difference = cv2.subtract(laser, ambient)
    _, lit = cv2.threshold(difference, BASELINE_THRESHOLD_DN, 255, cv2.THRESH_TOZERO)
    columns = np.arange(lit.shape[1], dtype=np.float32)
    peak = lit.argmax(axis=1)
    window = np.abs(columns[None, :] - peak[:, None]) <= BASELINE_WINDOW_PX
    weights = np.where(window, lit, 0).astype(np.float32)
    total = weights.sum(axis=1)
    centres = np.full(len(total), np.nan)
    seen = total > 0
    centres[seen] = (weights[seen] @ columns) / total[seen]
    return centres


@contextmanager
def _one_core() -> Iterator[None]:
    """Pin the process to one CPU (so BLAS threads share it too) and OpenCV to one thread."""
    threads = cv2.getNumThreads()
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    cv2.setNumThreads(1)
    if cpus:
        os.sched_setaffinity(0, {min(cpus)})
    try:
        yield
    finally:
        cv2.setNumThreads(threads)
        if cpus:
            os.sched_setaffinity(0, cpus)


def _frames_per_s(extract: Callable[[np.ndarray, np.ndarray], object], pairs: list) -> float:
    """Frames per second: the median of three passes over the frames."""
    extract(*pairs[0][:2])  # warm-up: caches, lazily built kernels
    passes = []
    for _ in range(3):
        started = time.perf_counter()
        for laser, ambient, _truth in pairs:
            extract(laser, ambient)
        passes.append(len(pairs) / (time.perf_counter() - started))
    return float(np.median(passes))


def _speed(pairs: list) -> list[Figure]:
    with _one_core():
        baseline = _frames_per_s(_horus_com, pairs)
        figures = [
            Figure(
                f"stripes_{method}_640x480",
                _frames_per_s(
                    partial(extract_stripe, settings=StripeSettings(method=method)), pairs
                ),
                "frames/s",
                baseline,
                higher_is_better=True,
            )
            for method in METHODS
        ]
    return [*figures, Figure("stripes_horus_style_640x480", baseline, "frames/s")]


def _fixture_accuracy(pairs: list) -> list[Figure]:
    figures = []
    for method in METHODS:
        scores = fixture_scores(pairs, StripeSettings(method=method))
        figures += [
            Figure(f"stripes_fig10_{method}_rms", scores["rms"], "px"),
            Figure(f"stripes_fig10_{method}_bias", scores["bias"], "px"),
            Figure(f"stripes_fig10_{method}_valid", scores["valid_fraction"], "fraction"),
            Figure(f"stripes_fig10_{method}_outliers", scores["outliers"], "centres"),
        ]
    return figures


def _synthetic_accuracy() -> list[Figure]:
    figures = []
    for snr in SNRS:
        frames = sweep_frames(NARROW_PX + WIDE_PX, AMPLITUDES_DN, snr, seed=int(snr))
        narrow = [f for f in frames if f[0] in NARROW_PX]
        for method in METHODS:
            settings = StripeSettings(method=method)
            errors, valid = sweep_errors(frames, settings)
            narrow_errors, _ = sweep_errors(narrow, settings)
            name = f"stripes_synthetic_snr{snr:.0f}_{method}"
            figures += [
                Figure(f"{name}_rms", float(np.sqrt(np.mean(errors**2))), "px"),
                Figure(f"{name}_narrow_rms", float(np.sqrt(np.mean(narrow_errors**2))), "px"),
                Figure(f"{name}_bias", float(np.mean(errors)), "px"),
                Figure(f"{name}_valid", valid, "fraction"),
            ]
    return figures


def _fabscan_residual() -> list[Figure]:
    if not FABSCAN.is_dir():
        return []
    frames = [f for f in fabscan_frames() if f[0] != FABSCAN_OFF_BOARD]
    figures = []
    for method in METHODS:
        settings = StripeSettings(method=method)
        rms = [
            curve_residual(extract_stripe(image, None, settings=settings), rows)[0]
            for _, image, rows in frames
        ]
        figures += [
            Figure(f"stripes_fabscan_{method}_curve_rms_median", float(np.median(rms)), "px"),
            Figure(f"stripes_fabscan_{method}_curve_rms_worst", float(np.max(rms)), "px"),
        ]
    return figures


def run() -> list[Figure]:
    pairs = fixture_frames(SessionReader(SESSIONS / "fig10"))
    return _speed(pairs) + _fixture_accuracy(pairs) + _synthetic_accuracy() + _fabscan_residual()


if __name__ == "__main__":
    for figure in run():
        print(figure.line())
