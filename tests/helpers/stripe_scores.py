"""Scores of extracted stripe centres against the truth: of synthetic frames, of a simulated
session's frames, and of real frames, whose centres must lie on a smooth curve."""

from __future__ import annotations

import numpy as np

from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.drivers.session import SessionReader
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import Stripe, StripeSettings, extract_stripe
from tests.helpers.simulated import read_truth
from tests.helpers.synthetic_stripes import SyntheticStripe

NARROW_PX = (0.8, 1.0, 1.2)  # stripe sigmas where three pixels carry the profile
WIDE_PX = (1.6, 2.0, 2.5, 3.0)
AMPLITUDES_DN = (60.0, 120.0, 200.0)
MODERATE_SNR = 40.0


def sweep_errors(
    frames: list[tuple[float, float, SyntheticStripe]], settings: StripeSettings
) -> tuple[np.ndarray, float]:
    """Errors (px) of the valid centres of synthetic frames, and the fraction that is valid."""
    errors, valid = [], 0
    for _, _, frame in frames:
        stripe = extract_stripe(frame.laser, frame.ambient, settings=settings)
        errors.append(stripe.centre[stripe.valid] - frame.truth[stripe.valid])
        valid += int(stripe.valid.sum())
    return np.concatenate(errors), valid / sum(len(f.truth) for _, _, f in frames)


def fixture_frames(session: SessionReader) -> list[tuple[np.ndarray, np.ndarray, dict]]:
    """(laser, ambient, truth) for every laser frame of a simulated session."""
    truth = read_truth(session)
    out = []
    for frames in session.sweeps().values():
        ambient = {f.camera: session.read_image(f) for f in frames if f.laser == -1}
        for f in frames:
            if f.laser >= 0:
                out.append((session.read_image(f), ambient[f.camera], truth.get(f.seq)))
    return out


def score_on_truth(stripe: Stripe, truth: dict | None) -> tuple[np.ndarray, int, int]:
    """Against a frame's true centres: the errors (px) of the valid centres on rows with
    exactly one true centre, the number of such rows, and the number of valid centres more
    than 1 px from every true centre of their row (outliers)."""
    height = len(stripe.line)
    rows = np.zeros(0, int) if truth is None else truth["rows"]
    cols = np.zeros(0) if truth is None else truth["cols"]
    counts = np.bincount(rows, minlength=height)
    # the true columns of each row side by side, inf where a row has fewer
    order = np.argsort(rows, kind="stable")
    rows, cols = rows[order], cols[order]
    slot = np.arange(len(rows)) - np.searchsorted(rows, rows)
    table = np.full((height, max(1, counts.max(initial=0))), np.inf)
    table[rows, slot] = cols
    distance = np.min(np.abs(table - stripe.centre[:, None]), axis=1)
    clean = counts == 1
    errors = stripe.centre[clean & stripe.valid] - table[clean & stripe.valid, 0]
    return errors, int(clean.sum()), int(np.sum(stripe.valid & (distance > 1.0)))


def fixture_scores(pairs: list, settings: StripeSettings) -> dict[str, float]:
    """RMS and bias (px) over clean rows' centres within 1 px of the truth, the valid fraction
    of clean rows, and the outliers (> 1 px from any true centre) over all valid centres."""
    return _scores(
        (extract_stripe(laser, ambient, settings=settings), truth)
        for laser, ambient, truth in pairs
    )


def session_scores(session: SessionReader, settings: StripeSettings) -> dict[str, float]:
    """:func:`fixture_scores` of every laser frame of a simulated session, its stripes read as
    the triangulation reads them (its rig's intensities and regions), and the share of
    measured lines whose core was clipped."""
    stripes = RigStripes(load_rig_calibration(session.calibration_dir / "rig.yaml"), settings)
    truth = read_truth(session)
    found = []
    for frames in session.sweeps().values():
        ambient = {f.camera: session.read_image(f) for f in frames if f.laser == -1}
        for f in frames:
            if f.laser >= 0:
                image = session.read_image(f)
                stripe = stripes.extract(image, ambient.get(f.camera), f.camera, f.laser)
                found.append((stripe, truth.get(f.seq)))
    scores = _scores(found)
    valid = sum(int(stripe.valid.sum()) for stripe, _ in found)
    scores["clipped_fraction"] = sum(int(s.clipped[s.valid].sum()) for s, _ in found) / valid
    scores["median_width_px"] = float(np.nanmedian(np.concatenate([s.width for s, _ in found])))
    return scores


def _scores(found) -> dict[str, float]:
    errors, clean, outliers, valid = [], 0, 0, 0
    for stripe, truth in found:
        e, n, o = score_on_truth(stripe, truth)
        errors.append(e)
        clean += n
        outliers += o
        valid += int(stripe.valid.sum())
    e = np.concatenate(errors)
    inliers = e[np.abs(e) <= 1.0]
    return {
        "rms": float(np.sqrt(np.mean(inliers**2))),
        "bias": float(np.mean(inliers)),
        "valid_fraction": len(e) / clean,
        "outliers": outliers,
        "outlier_fraction": outliers / valid,
    }


def curve_residual(stripe: Stripe, rows: tuple[float, float]) -> tuple[float, float]:
    """RMS residual (px) of the valid centres in ``rows`` to a cubic u(v), fitted, refitted
    without the points more than 3 px off, and the fraction of points kept."""
    v, u = stripe.pixels()[:, 1], stripe.pixels()[:, 0]
    inside = (v >= rows[0]) & (v <= rows[1])
    v, u = v[inside], u[inside]
    keep = np.abs(u - np.polyval(np.polyfit(v, u, 3), v)) <= 3.0
    residual = u[keep] - np.polyval(np.polyfit(v[keep], u[keep], 3), v[keep])
    return float(np.sqrt(np.mean(residual**2))), float(keep.mean())
