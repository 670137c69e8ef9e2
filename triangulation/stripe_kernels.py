"""Compiled per-line kernels of the stripe extractor (``triangulation.stripes``): the width,
clipped core, ambiguity test and centre fit of each scan line, and the tracing of the stripe
along its lines.

Every kernel works on the H×W background-subtracted image ``difference`` (uint8, DN) with the
stripe searched along its rows, and reads a line's profile smoothed along the stripe: the
weighted mean, with the binomial ``smoothing`` weights, of the same column over the line and
as many neighbours on each side (fewer at the image's first and last lines, and, for the fits,
only neighbours that continue the stripe). Positions are in px, pixel k's centre at k.0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

REJECT_OK, REJECT_NO_PEAK, REJECT_SATURATED, REJECT_AMBIGUOUS, REJECT_BAD_FIT = 0, 1, 2, 3, 4
REJECT_PARTLY_LIT, REJECT_OUTSIDE, REJECT_TOO_WIDE = 5, 6, 7

METHOD_COM, METHOD_GAUSSIAN = 0, 1  # the fits of fit_lines

_LOG_DN = np.log(np.maximum(np.arange(256), 1.0))  # ln of each DN value, by table
# The Gaussian ridge's basis 1, x, x², y, x y, y² as powers of x and of y.
_X_POWER = np.array([0, 1, 2, 0, 1, 0])
_Y_POWER = np.array([0, 0, 0, 1, 1, 2])


@njit(cache=True, inline="always")
def _profile(difference, smoothing, line, first, last, x):
    """The line's profile at column ``x`` (DN), smoothed over lines ``first`` … ``last``."""
    total = 0.0
    weight = 0.0
    half = (len(smoothing) - 1) // 2
    for other in range(first, last + 1):
        w = smoothing[other - line + half]
        total += w * difference[other, x]
        weight += w
    return total / weight


@njit(cache=True)
def measure_lines(
    difference: np.ndarray,
    clip: np.ndarray,
    column: np.ndarray,
    inside: np.ndarray,
    saturation_dn: int,
    smoothing: np.ndarray,
    max_width_px: float,
    weak_dn: float,
    ambiguity_ratio: float,
    dip_ratio: float,
    reason: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per line, the stripe's middle (px, halfway between its half-maximum crossings), its full
    width at half maximum (px), whether its core is clipped, and the first and last pixel of the
    clipped run (the brightest pixel where there is none). Lines whose ``reason`` is not
    REJECT_OK on entry are left alone; the others that have no measurable stripe get their
    reason here (no peak, too wide, cut by the edge of the image or region, ambiguous).

    ``clip`` (H×W uint8) is the raw frame the clipping is read in, at or above
    ``saturation_dn``. ``column`` (H,) is each line's brightest pixel in ``difference``.
    ``inside`` (H×W bool) is the laser's image region, outside which ``difference`` is zero,
    or a (0, 0) array for the whole image.
    """
    height, width = difference.shape
    half = (len(smoothing) - 1) // 2
    middle = np.full(height, np.nan)
    stripe_width = np.full(height, np.nan)
    clipped = np.zeros(height, np.bool_)
    run_start = column.copy()
    run_stop = column.copy()
    for line in range(height):
        if reason[line] != REJECT_OK:
            continue
        c = column[line]
        if difference[line, c] <= weak_dn:
            reason[line] = REJECT_NO_PEAK
            continue
        # Symmetric about the line at the image's ends too, so that a tilted stripe's centre
        # is not pulled towards the lines inside.
        reach = min(half, line, height - 1 - line)
        first, last = line - reach, line + reach
        # A clipped core is a plateau whose first pixel the brightest-pixel search lands on;
        # its middle is where the stripe's centre lies.
        if clip[line, c] >= saturation_dn:
            clipped[line] = True
            while run_start[line] > 0 and clip[line, run_start[line] - 1] >= saturation_dn:
                run_start[line] -= 1
            while run_stop[line] < width - 1 and clip[line, run_stop[line] + 1] >= saturation_dn:
                run_stop[line] += 1
            c = (run_start[line] + run_stop[line]) // 2
        top = _profile(difference, smoothing, line, first, last, c)
        level = 0.5 * top
        # The half-maximum crossings, each interpolated between the last sample above the
        # level and the first at or below it; a stripe cut by the edge of the image or of the
        # region has none there.
        left = c
        while left > 0 and _profile(difference, smoothing, line, first, last, left - 1) > level:
            left -= 1
            if c - left > max_width_px:
                break
        right = c
        while (
            right < width - 1
            and _profile(difference, smoothing, line, first, last, right + 1) > level
        ):
            right += 1
            if right - c > max_width_px:
                break
        if right - left > max_width_px:
            reason[line] = REJECT_TOO_WIDE
            continue
        if left == 0 or right == width - 1:
            reason[line] = REJECT_BAD_FIT
            continue
        if inside.size and not (inside[line, left - 1] and inside[line, right + 1]):
            reason[line] = REJECT_BAD_FIT
            continue
        inner = _profile(difference, smoothing, line, first, last, left)
        outer = _profile(difference, smoothing, line, first, last, left - 1)
        left_cross = left - (inner - level) / (inner - outer)
        inner = _profile(difference, smoothing, line, first, last, right)
        outer = _profile(difference, smoothing, line, first, last, right + 1)
        right_cross = right + (inner - level) / (inner - outer)
        stripe_width[line] = right_cross - left_cross
        middle[line] = 0.5 * (left_cross + right_cross)
        threshold = max(ambiguity_ratio * top, weak_dn)
        if _second_peak(
            difference, smoothing, line, first, last, left, right, threshold, dip_ratio
        ):
            reason[line] = REJECT_AMBIGUOUS
    return middle, stripe_width, clipped, run_start, run_stop


@njit(cache=True)
def fit_lines(
    difference: np.ndarray,
    clip: np.ndarray,
    saturation_dn: int,
    smoothing: np.ndarray,
    method: int,
    window_px: int,
    reach_widths: float,
    link_px: float,
    middle: np.ndarray,
    stripe_width: np.ndarray,
    clipped: np.ndarray,
    run_start: np.ndarray,
    run_stop: np.ndarray,
    reason: np.ndarray,
) -> np.ndarray:
    """The com or Gaussian centre (px) of each line still accepted after
    :func:`measure_lines`, from the lines round it that continue its stripe: up to the
    smoothing's reach either side, as far as each next line is accepted and its middle within
    ``link_px`` of the one before, and as many on each side, so that lines across a depth jump
    or past the stripe's end are not mixed in. Lines whose fit cannot be trusted get their
    reason in ``reason``.
    """
    height, width = difference.shape
    half = (len(smoothing) - 1) // 2
    centre = np.full(height, np.nan)
    scratch = np.empty((4, 8, 8))  # the Gaussian fit's moments, equations and factor
    for line in range(height):
        if reason[line] != REJECT_OK:
            continue
        before = 0
        while (
            before < half
            and line - before > 0
            and reason[line - before - 1] == REJECT_OK
            and abs(middle[line - before - 1] - middle[line - before]) <= link_px
        ):
            before += 1
        after = 0
        while (
            after < half
            and line + after < height - 1
            and reason[line + after + 1] == REJECT_OK
            and abs(middle[line + after + 1] - middle[line + after]) <= link_px
        ):
            after += 1
        reach = min(before, after)
        first, last = line - reach, line + reach
        anchor = int(math.floor(middle[line] + 0.5))
        if method == METHOD_GAUSSIAN:
            value, fit = _gaussian_centre(
                difference,
                clip,
                saturation_dn,
                smoothing,
                line,
                first,
                last,
                anchor,
                stripe_width[line],
                reach_widths,
                run_start[line] if clipped[line] else -1,
                run_stop[line] if clipped[line] else -1,
                scratch,
            )
            if fit == REJECT_OK and abs(value - middle[line]) > max(1.5, 0.5 * stripe_width[line]):
                fit = REJECT_BAD_FIT
            reason[line] = fit
            centre[line] = value
        else:
            window = max(window_px, int(math.ceil(stripe_width[line])))
            start, stop = anchor - window, anchor + window
            if start < 0 or stop > width - 1:
                reason[line] = REJECT_BAD_FIT
                continue
            mass = 0.0
            moment = 0.0
            for x in range(start, stop + 1):
                value = _profile(difference, smoothing, line, first, last, x)
                mass += value
                moment += value * x
            centre[line] = moment / mass
    return centre


@njit(cache=True)
def _second_peak(difference, smoothing, line, first, last, left, right, threshold, dip_ratio):
    """Whether the line holds, beyond the stripe's half-maximum extent ``left`` … ``right``, a
    profile value of at least ``threshold`` with a dip between it and the stripe to at most
    ``dip_ratio`` times that value: a second stripe, not the stripe's own shoulder.

    The raw line is read first, and the smoothed profile only on a side where a raw pixel
    reaches the threshold, so that a line with nothing beside its stripe costs one pass.
    """
    width = difference.shape[1]
    for step in (-1, 1):
        start = left - 1 if step < 0 else right + 1
        stop = -1 if step < 0 else width
        # A plain maximum over the raw bytes, which the compiler vectorises.
        brightest = 0
        for x in range(min(start, stop + 1), max(start + 1, stop)):
            brightest = max(brightest, difference[line, x])
        if brightest < threshold:
            continue
        lowest = np.inf
        for x in range(start, stop, step):
            value = _profile(difference, smoothing, line, first, last, x)
            if value >= threshold and lowest <= dip_ratio * value:
                return True
            lowest = min(lowest, value)
    return False


@njit(cache=True)
def _gaussian_centre(
    difference,
    clip,
    saturation_dn,
    smoothing,
    line,
    first,
    last,
    anchor,
    full_width,
    reach_widths,
    run_start,
    run_stop,
    scratch,
):
    """The centre (px) on ``line`` of the Gaussian ridge fitted to the lines ``first`` …
    ``last`` within ``reach_widths`` stripe widths (FWHM) of ``anchor`` (for a clipped core, one
    width and two pixels past the clipped run at least), and REJECT_OK or why the fit cannot be
    trusted.

    The ridge is log I = a + b x + c x² + d y + e x y + f y² (x along the line from the anchor,
    y across the lines from ``line``): a Gaussian profile whose centre moves linearly and whose
    height varies from line to line, so a tilted stripe is fitted without being widened, and
    its centre on the line is -b / 2c. Weighted least squares with weights I² times the line's
    ``smoothing`` weight: the logarithm's noise is about sigma / I, so bright samples count
    most and the dim tails and background hardly at all. Clipped samples (raw at or above
    ``saturation_dn``) carry no level and are left out, so a clipped core (``run_start`` …
    ``run_stop`` on the line, -1 when none) is located from its flanks, which must then both be
    there. A centre more than half a pixel from the anchor is fitted again round the pixel it
    lies in, so that a wide stripe's samples lie evenly about it. ``scratch`` is (4, 8, 8)
    float64 working space.
    """
    width = difference.shape[1]
    half = (len(smoothing) - 1) // 2
    if run_start < 0:
        reach = max(reach_widths * full_width, 1.0)
    else:  # a clipped core is read off its flanks: out past half maximum, two samples at least
        reach = max(full_width, 0.5 * (run_stop - run_start) + 2.0)
    span = int(math.floor(reach))
    normal, lower, moments = scratch[0], scratch[1], scratch[2]
    right_side, solution = scratch[3, 0], scratch[3, 1]
    vertex = np.nan
    for _attempt in range(2):
        if anchor < 1 or anchor > width - 2:
            return np.nan, REJECT_BAD_FIT
        # Per line the weighted moments of x (to x⁴) and of log I times x (to x²); the normal
        # equations are their sums over the lines times powers of y (to y⁴).
        moments[:] = 0.0
        below = above = 0
        for other in range(first, last + 1):
            line_weight = smoothing[other - line + half]
            m0 = m1 = m2 = m3 = m4 = r0 = r1 = r2 = 0.0
            for column in range(max(0, anchor - span), min(width - 1, anchor + span) + 1):
                x = float(column - anchor)
                if x * x > reach * reach or clip[other, column] >= saturation_dn:
                    continue
                level = difference[other, column]
                if level == 0:
                    continue
                if run_start >= 0 and other == line:
                    below += column < run_start
                    above += column > run_stop
                weight = float(level) * float(level)
                weighted_log = weight * _LOG_DN[level]
                x2 = x * x
                m0 += weight
                m1 += weight * x
                m2 += weight * x2
                m3 += weight * x2 * x
                m4 += weight * x2 * x2
                r0 += weighted_log
                r1 += weighted_log * x
                r2 += weighted_log * x2
            y_power = line_weight
            for j in range(5):
                moments[0, j] += y_power * m0
                moments[1, j] += y_power * m1
                moments[2, j] += y_power * m2
                moments[3, j] += y_power * m3
                moments[4, j] += y_power * m4
                moments[5, j] += y_power * r0
                moments[6, j] += y_power * r1
                moments[7, j] += y_power * r2
                y_power *= other - line
        # The basis 1, x, x², y, x y, y² as powers of (x, y).
        for i in range(6):
            right_side[i] = moments[5 + _X_POWER[i], _Y_POWER[i]]
            for j in range(i, 6):
                normal[i, j] = moments[_X_POWER[i] + _X_POWER[j], _Y_POWER[i] + _Y_POWER[j]]
        if run_start >= 0 and (below == 0 or above == 0):
            return np.nan, REJECT_SATURATED
        # With a single line (or all neighbours dark) the y terms have no data: fit x alone.
        size = 6 if first < last else 3
        if not _solve_symmetric(normal, right_side, size, lower, solution) or not solution[2] < 0:
            return np.nan, REJECT_BAD_FIT
        offset = -solution[1] / (2.0 * solution[2])
        vertex = anchor + offset
        if abs(offset) <= 0.5:
            break
        anchor = int(math.floor(vertex + 0.5))
    return vertex, REJECT_OK


@njit(cache=True)
def _solve_symmetric(normal, right_side, size, lower, solution):
    """Solve the first ``size`` normal equations (upper triangle of ``normal`` filled) into
    ``solution`` by Cholesky, ``lower`` the factor's working space; False when they are not
    positive definite (too few samples)."""
    for i in range(size):
        for j in range(i + 1):
            total = normal[j, i]
            for k in range(j):
                total -= lower[i, k] * lower[j, k]
            if i == j:
                if not total > 1e-12 * normal[0, 0]:
                    return False
                lower[i, i] = math.sqrt(total)
            else:
                lower[i, j] = total / lower[j, j]
    for i in range(size):
        total = right_side[i]
        for k in range(i):
            total -= lower[i, k] * solution[k]
        solution[i] = total / lower[i, i]
    for i in range(size - 1, -1, -1):
        total = solution[i]
        for k in range(i + 1, size):
            total -= lower[k, i] * solution[k]
        solution[i] = total / lower[i, i]
    return True


@njit(cache=True)
def trace_segments(
    centre: np.ndarray,
    peak: np.ndarray,
    reason: np.ndarray,
    threshold: float,
    link_px: float,
    end_falloff: float,
) -> None:
    """Hysteresis along the stripe and the trimming of its partly lit ends, on ``reason`` in
    place. A segment is a run of neighbouring lines, each accepted so far, whose centres lie
    within ``link_px``; one with no line whose ``peak`` is above ``threshold`` is noise
    (REJECT_NO_PEAK). At each end of a segment the last line is dropped (REJECT_PARTLY_LIT)
    when its peak is below ``end_falloff`` × the next line's: that line's pixels lie where a
    silhouette cuts the stripe, lit only by the blur of the line beside it, so its ray meets
    no lit surface.

    One compiled pass: as numpy array operations on 480 lines it cost 90 µs a frame, a fifth
    of the whole extraction; this costs about 2 µs.
    """
    n = len(reason)
    start = 0
    while start < n:
        if reason[start] != REJECT_OK:
            start += 1
            continue
        stop = start + 1  # the segment is lines start … stop-1
        while (
            stop < n
            and reason[stop] == REJECT_OK
            and abs(centre[stop] - centre[stop - 1]) <= link_px
        ):
            stop += 1
        strong = False
        for line in range(start, stop):
            strong = strong or peak[line] > threshold
        if not strong:
            reason[start:stop] = REJECT_NO_PEAK
        elif stop - start > 1:
            if peak[start] < end_falloff * peak[start + 1]:
                reason[start] = REJECT_PARTLY_LIT
            if peak[stop - 1] < end_falloff * peak[stop - 2]:
                reason[stop - 1] = REJECT_PARTLY_LIT
        start = stop
