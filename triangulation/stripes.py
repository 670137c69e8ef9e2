"""Sub-pixel laser-stripe centres: one per scan line of an image, vectorised over the image.

A vertical stripe (it runs down the image) gets one centre per image row, searched along the
row; a horizontal one gets one per column (the image is transposed and searched the same way).
Per line: the brightest pixel of the background-subtracted image (inside the laser's image
region, where one is given), the stripe's full width at half maximum measured there, and a
sub-pixel centre by the chosen method, or a rejection code. Positions are in px with the
pixel-centre convention (pixel k's centre is k.0); intensities in DN.

The stripe sets its own scale: the width is measured on every line (between the interpolated
half-maximum crossings of its profile, smoothed along the stripe over ``line_smoothing`` lines
either side with binomial weights, which also averages out speckle), and the com window, the
Gaussian fit's reach, Steger's smoothing and the ambiguity test all follow it, so a 2 px
simulated stripe and a 14 px real one are read by the same defaults. The com and Gaussian
methods use, besides the line, the lines either side that continue its stripe (up to
``line_smoothing``, each accepted and its middle within ``link_px`` of the one before, as many
on each side): one line alone cannot beat the Cramér-Rao bound of its own noise, and lines
across a depth jump or past the stripe's end are not mixed in.

Methods:
- ``com``: centre of mass of the smoothed profile within max(``window_px``, one width) of the
  stripe's middle (halfway between its half-maximum crossings).
- ``gaussian``: a Gaussian ridge fitted by weighted least squares, log I = a + b x + c x² +
  d y + e x y + f y² over the linked lines (x along the line, y across lines), to the samples
  within ``gaussian_reach`` widths of the middle, each weighted by its intensity squared (and
  its line's binomial weight): a Gaussian profile whose centre moves linearly and whose height
  varies from line to line, so a tilted stripe is not widened; the centre on the line is
  -b / 2c, fitted again round its pixel when it lands more than half a pixel away. On a narrow
  stripe alone that is the classic three-point formula.
- ``steger``: Steger's ridge point. The gradient and Hessian of the Gaussian-smoothed difference
  at a pixel give the ridge normal n (the Hessian's eigenvector of its most negative
  eigenvalue) and the ridge's offset t = -(n·∇)/(nᵀHn) along it; the ridge line through that
  point meets the scan line at u = x0 + t/n_x. It is evaluated at the stripe's middle pixel and
  its two neighbours along the line, and the one the ridge passes closest to is kept (the ridge
  point lies in that pixel, as in Steger's method). The smoothing is ``steger_sigma_px`` or,
  for a wider stripe, the frame's median width across the stripe over 2√3 (Steger's condition
  for a bar of that width to keep one ridge).

A clipped core, where the raw frame is at or above ``saturation_dn`` (the frame's own level for
grey images, the highest channel the intensity reads for colour ones), is a plateau with no
peak: the line is sought round the plateau's middle, the Gaussian fit leaves the clipped
samples out and fits the unclipped flanks (out to one width, two pixels past the plateau at
least), and the line is flagged (``Stripe.clipped``).

Rejections, never guesses (``reason``, one uint8 code per line):
``REJECT_OUTSIDE`` the line has no pixel inside the laser's image region;
``REJECT_NO_PEAK`` the brightest pixel does not exceed max(``threshold_sigma`` × the noise sigma,
``min_peak_dn``), nor the weak threshold max(``weak_threshold_sigma`` × sigma,
``weak_min_peak_dn``) on a line joined to one above the first through neighbouring lines whose
centres lie within ``link_px`` of each other (hysteresis, as in Canny's edge tracing: a faint
stretch of a stripe on a grazing surface is kept, an isolated noise peak is not);
``REJECT_TOO_WIDE`` the stripe is wider than ``max_width_px`` at half maximum (a stripe running
along the scan line, a lit surface, blooming);
``REJECT_AMBIGUOUS`` beyond the stripe's half-maximum extent the line's profile reaches
``ambiguity_ratio`` × the stripe's peak (and the weak threshold) with a dip to at most
``dip_ratio`` × that value between them: a reflection or a second surface, not the stripe's own
shoulder;
``REJECT_SATURATED`` a clipped core without unclipped samples on both sides for the Gaussian fit;
``REJECT_BAD_FIT`` the method's fit cannot be trusted: the stripe reaches the edge of the image
or of the region before falling to half its peak, what the method reads is not all inside the
image (gaussian ±1 px, com its window; steger its kernel's radius along and across the line, so
also the first and last few lines), no maximum, or a vertex farther from the middle than 1.5 px
or half the width (gaussian), or no ridge (the Hessian has no negative eigenvalue) or a ridge
point more than max(``steger_max_offset_px``, half the width) from its pixel (steger);
``REJECT_PARTLY_LIT`` the end line of a run of joined lines whose peak is below ``end_falloff`` ×
the peak of the line next to it: where a silhouette cuts the stripe, the first line past the
cut is lit only by the blur of its neighbour, and its ray meets the laser plane in mid-air (on
the Fig. 10 fixture these lines put 1-voxel halos round the obstacles and, through the cross
check, took good points of the other camera with them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist

import cv2
import numpy as np

from stripescan.calibration.laser_imaging import Intensity
from stripescan.triangulation.stripe_kernels import (
    METHOD_COM,
    METHOD_GAUSSIAN,
    REJECT_AMBIGUOUS,
    REJECT_BAD_FIT,
    REJECT_NO_PEAK,
    REJECT_OK,
    REJECT_OUTSIDE,
    REJECT_PARTLY_LIT,
    REJECT_SATURATED,
    REJECT_TOO_WIDE,
    fit_lines,
    measure_lines,
    subtract_rows,
    trace_segments,
    upper_quartile,
)
from stripescan.triangulation.stripe_settings import METHODS, StripeSettings

ORIENTATIONS = ("vertical", "horizontal")
_FITS = {"com": METHOD_COM, "gaussian": METHOD_GAUSSIAN}  # the methods fit_lines does

__all__ = [
    "METHODS",
    "ORIENTATIONS",
    "REJECT_AMBIGUOUS",
    "REJECT_BAD_FIT",
    "REJECT_NAMES",
    "REJECT_NO_PEAK",
    "REJECT_OK",
    "REJECT_OUTSIDE",
    "REJECT_PARTLY_LIT",
    "REJECT_SATURATED",
    "REJECT_TOO_WIDE",
    "Stripe",
    "StripeSettings",
    "extract_stripe",
    "noise_sigma",
    "steger_sigma_px",
]

REJECT_NAMES = (
    "ok",
    "no peak",
    "saturated",
    "ambiguous",
    "bad fit",
    "partly lit stripe end",
    "outside the laser's region",
    "too wide",
)

_NOISE_SAMPLE = 2500  # pixels read for the noise: sigma to a few per cent, in microseconds
_STANDARD_NORMAL = NormalDist()
_STEGER_SIGMA_STEP_PX = 0.25  # Steger's adapted smoothing is rounded up to this, to reuse kernels


@dataclass(frozen=True, eq=False)
class Stripe:
    """One image's stripe: per scan line (image row for vertical stripes, column for horizontal)
    the sub-pixel centre along the line, or why there is none.

    ``line`` (L,) int: the scan line index, 0..L-1, every line of the image, valid or not.
    ``centre`` (L,) float64: position along the line (px, pixel k's centre is k.0), nan where not
    valid. ``peak`` (L,) float64: the brightest background-subtracted pixel of the line (DN),
    for every line, and ``peak_at`` (L,) int its position along the line (px). ``width`` (L,)
    float64: the stripe's full width at half maximum along the line (px), nan where it was not
    measured. ``clipped`` (L,) bool: the line's core is clipped in the raw frame (its centre
    comes from the unclipped flanks). ``valid`` (L,) bool. ``reason`` (L,) uint8: a
    ``REJECT_*`` code, ``REJECT_OK`` where valid. ``orientation``: "vertical" or "horizontal".
    """

    line: np.ndarray
    centre: np.ndarray
    peak: np.ndarray
    peak_at: np.ndarray
    width: np.ndarray
    clipped: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    orientation: str

    def pixels(self) -> np.ndarray:
        """(N, 2) float64 image coordinates (u = column, v = row; px) of the valid centres."""
        along = self.centre[self.valid]
        across = self.line[self.valid].astype(np.float64)
        if self.orientation == "vertical":
            return np.column_stack((along, across))
        return np.column_stack((across, along))

    def lines(self) -> np.ndarray:
        """(N,) int scan line index of each valid centre, in the order of ``pixels()``."""
        return self.line[self.valid]

    def rejected_pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 2) float64 image coordinates (px) of the rejected lines' brightest pixels where
        a stripe was seen (every reason but no peak and outside the region), and (M,) their
        ``REJECT_*`` codes."""
        seen = ~self.valid & (self.reason != REJECT_NO_PEAK) & (self.reason != REJECT_OUTSIDE)
        across = self.line[seen].astype(np.float64)
        along = self.peak_at[seen].astype(np.float64)
        if self.orientation == "vertical":
            return np.column_stack((along, across)), self.reason[seen]
        return np.column_stack((across, along)), self.reason[seen]


def extract_stripe(
    laser: np.ndarray,
    ambient: np.ndarray | None,
    *,
    orientation: str = "vertical",
    settings: StripeSettings = StripeSettings(),  # noqa: B008 - frozen, so a safe default
    region: np.ndarray | None = None,
    intensity: Intensity = Intensity(),  # noqa: B008 - frozen, so a safe default
) -> Stripe:
    """The stripe of a uint8 laser frame, its ambient frame (all lasers off) subtracted with
    saturation at zero; ``ambient=None`` takes the laser frame as the difference already.

    Frames are H×W grey or H×W×3 colour (B, G, R), whose ``intensity`` gives the laser's grey
    level. One centre per image row for a ``"vertical"`` stripe (L = H), per column for a
    ``"horizontal"`` one (L = W). ``region`` (H×W bool, image coordinates) is where the
    laser's stripe may be; no centre is taken outside it.
    """
    laser, clip = intensity.of(laser)
    if ambient is not None:
        if ambient.shape[:2] != laser.shape:
            raise ValueError(f"ambient frame must be {laser.shape} (H×W), not {ambient.shape}")
        ambient, _ = intensity.of(ambient)
    if region is not None and (region.shape != laser.shape or region.dtype != np.bool_):
        raise ValueError(f"region must be bool {laser.shape}, not {region.dtype} {region.shape}")
    if orientation == "horizontal":
        laser, clip = cv2.transpose(laser), cv2.transpose(clip)
        ambient = None if ambient is None else cv2.transpose(ambient)
        region = None if region is None else np.ascontiguousarray(region.T)
    elif orientation != "vertical":
        raise ValueError(f"orientation must be one of {ORIENTATIONS}, not {orientation!r}")
    return Stripe(**_scan_rows(laser, clip, ambient, region, settings), orientation=orientation)


def noise_sigma(difference: np.ndarray) -> float:
    """Robust noise sigma (DN) of a background-subtracted uint8 image, from about 2,500 pixels
    on a regular grid (every 11th row and column of a 640×480 image): see
    :func:`_sigma_of_counts`."""
    if difference.ndim != 2 or difference.dtype != np.uint8:
        raise ValueError(f"difference must be uint8 H×W, not {difference.dtype} {difference.shape}")
    step = _noise_step(difference.size)
    return _sigma_of_counts(np.bincount(difference[::step, ::step].ravel(), minlength=256))


def _sigma_of_counts(counts: np.ndarray) -> float:
    """Noise sigma (DN) of a sample of a background-subtracted image given as its histogram
    ``counts`` (256,) over 0 … 255 DN.

    The background of a difference is noise about zero, clipped at zero where the subtraction
    saturates, and a stripe only adds to it; so the positive side is read, where a stripe that
    covers a few per cent of the pixels raises the estimate by a few per cent. With k one more
    than the sample's upper quartile (at least 1 DN) and p the fraction of the sample at k or
    above (at most a quarter), Gaussian noise rounded to whole DN has sigma
    (k - 1/2) / Φ⁻¹(1 - p), the sigma before rounding. 0.0 for a noiseless background; inf when
    the upper quartile is 255 DN, where no noise can be read.
    """
    k, at_or_above, size = upper_quartile(counts)
    if k > 255:
        return math.inf
    if at_or_above == 0:
        return 0.0
    return (k - 0.5) / _STANDARD_NORMAL.inv_cdf(1.0 - at_or_above / size)


def _noise_step(size: int) -> int:
    """Grid step (px) that leaves about ``_NOISE_SAMPLE`` of ``size`` pixels."""
    return max(1, math.isqrt(size // _NOISE_SAMPLE))


def _scan_rows(
    laser: np.ndarray,
    clip: np.ndarray,
    ambient: np.ndarray | None,
    region: np.ndarray | None,
    settings: StripeSettings,
) -> dict:
    """The Stripe fields of a stripe searched along each row of the grey frames; ``clip`` is
    the frame clipping is read in."""
    height = laser.shape[0]
    difference, column, peak, reason, counts = subtract_rows(
        laser, ambient, region, _noise_step(laser.size)
    )
    sigma = _sigma_of_counts(counts)
    threshold = max(settings.threshold_sigma * sigma, settings.min_peak_dn)
    weak = max(settings.weak_threshold_sigma * sigma, settings.weak_min_peak_dn)
    smoothing = _binomial(settings.line_smoothing)
    middle, width, clipped, run_start, run_stop = measure_lines(
        difference,
        clip,
        column,
        region,
        settings.saturation_dn,
        smoothing,
        settings.max_width_px,
        weak,
        settings.ambiguity_ratio,
        settings.dip_ratio,
        reason,
    )
    if settings.method == "steger":
        centre = _steger_centres(difference, middle, width, reason, settings)
    else:
        centre = fit_lines(
            difference,
            clip,
            settings.saturation_dn,
            smoothing,
            _FITS[settings.method],
            settings.window_px,
            settings.gaussian_reach,
            settings.link_px,
            middle,
            width,
            clipped,
            run_start,
            run_stop,
            reason,
        )
    trace_segments(centre, peak, reason, threshold, settings.link_px, settings.end_falloff)
    valid = reason == REJECT_OK
    return {
        "line": np.arange(height),
        "centre": np.where(valid, centre, np.nan),
        "peak": peak,
        "peak_at": column,
        "width": width,
        "clipped": clipped,
        "valid": valid,
        "reason": reason,
    }


@lru_cache(maxsize=8)
def _binomial(half: int) -> np.ndarray:
    """The 2 half + 1 binomial weights (a Gaussian of sigma sqrt(half / 2) lines), summing to 1."""
    weights = np.array([math.comb(2 * half, k) for k in range(2 * half + 1)], np.float64)
    return weights / weights.sum()


def steger_sigma_px(across_width_px: float, settings: StripeSettings) -> float:
    """Steger's smoothing (px) for a stripe ``across_width_px`` wide (FWHM, across the stripe):
    ``settings.steger_sigma_px``, or width / 2√3 where that is more (rounded up to a quarter
    pixel), the least that keeps a bar-shaped profile of that width one ridge."""
    wanted = across_width_px / (2.0 * math.sqrt(3.0))
    step = _STEGER_SIGMA_STEP_PX
    return max(settings.steger_sigma_px, step * math.ceil(wanted / step))


def _steger_centres(
    difference: np.ndarray,
    middle: np.ndarray,
    width: np.ndarray,
    reason: np.ndarray,
    settings: StripeSettings,
) -> np.ndarray:
    """Steger's centre (px) on each line still accepted, round its middle's pixel; lines
    whose ridge is missing, too far, or whose kernel leaves the image get REJECT_BAD_FIT in
    ``reason``. The smoothing follows the frame's median width across the stripe."""
    height, columns = difference.shape
    ok = reason == REJECT_OK
    anchor = np.where(ok, np.floor(np.nan_to_num(middle) + 0.5), 0).astype(np.int64)
    sigma = settings.steger_sigma_px
    if np.count_nonzero(ok) >= 2:
        # Across the stripe, a row's width shrinks by the stripe's slope (px per row).
        lines = np.flatnonzero(ok)
        slope = np.abs(np.diff(middle[lines]) / np.diff(lines))
        across = width[lines[1:]] / np.hypot(1.0, slope)
        sigma = steger_sigma_px(float(np.median(across)), settings)
    bank, radius = _steger_bank(sigma)
    pad = radius + 1
    buffer = np.zeros((height + 2 * pad, columns + 2 * pad), np.uint8)
    buffer[pad : pad + height, pad : pad + columns] = difference
    at_peak = (np.arange(height) + pad) * buffer.shape[1] + pad + anchor
    offset, usable = _steger_offset(buffer, at_peak, bank, radius)
    reach = np.maximum(settings.steger_max_offset_px, 0.5 * np.nan_to_num(width))
    inside = (anchor >= pad) & (anchor < columns - pad)
    inside[:radius] = inside[height - radius :] = False
    fits = usable & (np.abs(offset) <= reach) & inside
    reason[ok & ~fits] = REJECT_BAD_FIT
    return anchor + offset


def _steger_offset(
    buffer: np.ndarray, at_peak: np.ndarray, bank: np.ndarray, radius: int
) -> tuple[np.ndarray, np.ndarray]:
    """Offset (px) along each row from the anchor pixel (flat index ``at_peak`` into the
    zero-padded ``buffer``) to where Steger's ridge crosses the row, and whether it is a ridge;
    ``bank`` and ``radius`` are :func:`_steger_bank`'s."""
    stride = buffer.shape[1]
    patch_offsets = (
        np.arange(-radius, radius + 1)[:, None] * stride + np.arange(-radius - 1, radius + 2)
    ).ravel()
    patch = buffer.reshape(-1).take(at_peak[:, None] + patch_offsets).astype(np.float32)
    gx, gy, gxx, gxy, gyy = (patch @ bank).reshape(-1, 5, 3).transpose(1, 0, 2)
    # Normal = the Hessian's eigenvector of its most negative eigenvalue, at right angles to
    # the eigenvector of the other, whose direction is half the angle below.
    theta = 0.5 * np.arctan2(2.0 * gxy, gxx - gyy)
    nx, ny = -np.sin(theta), np.cos(theta)
    curvature = 0.5 * (gxx + gyy) - np.hypot(0.5 * (gxx - gyy), gxy)  # = nᵀHn
    with np.errstate(divide="ignore", invalid="ignore"):  # no ridge: curvature * nx is 0
        along = -(nx * gx + ny * gy) / (curvature * nx)
    usable = (curvature < 0) & np.isfinite(along)
    best = np.argmin(np.where(usable, np.abs(along), np.inf), axis=1)
    rows = np.arange(len(at_peak))
    offset = (best - 1) + along[rows, best].astype(np.float64)
    return offset, usable[rows, best]


def _steger_radius(sigma_px: float) -> int:
    """Half-size (px) of the Steger kernels: three sigmas."""
    return max(1, math.ceil(3.0 * sigma_px))


@lru_cache(maxsize=8)
def _steger_bank(sigma_px: float) -> tuple[np.ndarray, int]:
    """Kernels that give gx, gy, gxx, gxy, gyy of the smoothed image at the peak pixel and its
    left and right neighbours from one (2r+1) × (2r+3) patch round the peak, as a
    ((2r+1)(2r+3), 15) float32 matrix (derivative-major), and r."""
    radius = _steger_radius(sigma_px)
    j = np.arange(-radius, radius + 1.0)
    smooth = np.exp(-0.5 * (j / sigma_px) ** 2)
    smooth /= smooth.sum()
    m2, m4 = np.sum(j**2 * smooth), np.sum(j**4 * smooth)
    # Scaled on the truncated, sampled Gaussian so that a ramp has slope 1 and a parabola
    # x²/2 curvature 1: the centre offset is their ratio, so their scales must agree.
    first = j * smooth / m2
    second = 2.0 * (j**2 - m2) * smooth / (m4 - m2**2)
    kernels = [  # (rows, columns) = (y, x)
        np.outer(smooth, first),
        np.outer(first, smooth),
        np.outer(smooth, second),
        np.outer(first, first),
        np.outer(second, smooth),
    ]
    size = 2 * radius + 1
    bank = np.zeros((size, size + 2, 5, 3))
    for d, kernel in enumerate(kernels):
        for candidate in range(3):  # the patch column where this candidate's kernel starts
            bank[:, candidate : candidate + size, d, candidate] = kernel
    return bank.reshape(-1, 15).astype(np.float32), radius
