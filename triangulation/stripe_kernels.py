"""Compiled kernels of the stripe extractor (``triangulation.stripes``): the background
subtraction and brightest pixel of each scan line in one pass over the frames, then per line
the width, clipped core, ambiguity test and centre fit, and the tracing of the stripe along its
lines.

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
# Columns per block of subtract_rows' brightest-pixel search: the maxima of whole blocks are
# vectorised, and only the first block holding the line's maximum is searched pixel by pixel.
_BLOCK_PX = 32

_LOG_DN = np.log(np.maximum(np.arange(256), 1.0))  # ln of each DN value, by table


@njit(cache=True, inline="always")
def _profile(difference, weights, first, last, x):
    """The line's profile at column ``x`` (DN), smoothed over lines ``first`` … ``last`` with
    ``weights`` (a row of :func:`_weights_by_reach`)."""
    total = 0.0
    for other in range(first, last + 1):
        total += weights[other - first] * difference[other, x]
    return total


@njit(cache=True)
def _weights_by_reach(smoothing):
    """Row r: the ``smoothing`` weights of the lines within r of a line, summing to 1 (the
    first 2 r + 1 entries), for r up to the smoothing's half-width."""
    half = (len(smoothing) - 1) // 2
    table = np.zeros((half + 1, len(smoothing)))
    for reach in range(half + 1):
        used = smoothing[half - reach : half + reach + 1]
        table[reach, : len(used)] = used / used.sum()
    return table


@njit(cache=True, inline="always")
def _lit(laser, ambient, region, line, x):
    """Laser minus ambient at (``line``, ``x``) (DN), saturated at zero, and zero outside the
    region; with ``ambient`` or ``region`` None, numba compiles the code without it."""
    value = laser[line, x]
    if ambient is not None:
        low = ambient[line, x]
        # uint8 throughout: a mixed signed type would make numba compute in float64
        value = np.uint8(value - low) if value > low else np.uint8(0)
    if region is not None and not region[line, x]:
        value = np.uint8(0)
    return value


@njit(cache=True, nogil=True)
def subtract_rows(
    laser: np.ndarray, ambient: np.ndarray | None, region: np.ndarray | None, noise_step: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One pass over the frames: the background-subtracted image and what each line's search
    starts from.

    ``laser`` H×W uint8 (DN); ``ambient`` H×W uint8, or None when the laser frame is the
    difference already; ``region`` H×W bool, the laser's image region outside which the
    difference is zero, or None for the whole image.

    Returns ``difference`` (H×W uint8, laser - ambient saturated at zero, inside the region);
    per line its brightest pixel ``column`` (H,) int64 (the first of equals) and that pixel's
    ``peak`` (H,) float64 (DN); ``reason`` (H,) uint8, REJECT_OUTSIDE where no pixel of the
    line is inside the region, else REJECT_OK; and ``counts`` (256,) int64, the histogram of
    the noise sample, every ``noise_step``-th line and column, unmasked: of ambient - laser
    saturated at zero (the noise's side no stripe reaches) or, without an ambient frame, of
    the laser frame.
    """
    height, width = laser.shape
    whole = width // _BLOCK_PX
    difference = np.empty((height, width), np.uint8)
    column = np.zeros(height, np.int64)
    peak = np.zeros(height)
    blocks = np.empty(whole, np.uint8)  # the line's block maxima
    reason = np.full(height, REJECT_OK, np.uint8)
    counts = np.zeros(256, np.int64)
    for line in range(height):
        row = difference[line]
        brightest = np.uint8(0)
        # Fixed-length inner loops over whole blocks, which the compiler vectorises.
        for block in range(whole):
            most = np.uint8(0)
            for x in range(block * _BLOCK_PX, (block + 1) * _BLOCK_PX):
                value = _lit(laser, ambient, region, line, x)
                row[x] = value
                most = max(most, value)
            blocks[block] = most
            brightest = max(brightest, most)
        for x in range(whole * _BLOCK_PX, width):
            value = _lit(laser, ambient, region, line, x)
            row[x] = value
            brightest = max(brightest, value)
        peak[line] = brightest
        # The first block holding the brightest value, then its first pixel holding it.
        block = 0
        while block < whole and blocks[block] < brightest:
            block += 1
        x = block * _BLOCK_PX
        while row[x] < brightest:
            x += 1
        column[line] = x
        if region is not None and not region[line].any():
            reason[line] = REJECT_OUTSIDE
        if line % noise_step == 0:
            for x in range(0, width, noise_step):
                if ambient is None:
                    counts[laser[line, x]] += 1
                else:
                    counts[_lit(ambient, laser, None, line, x)] += 1
    return difference, column, peak, reason, counts


@njit(cache=True)
def upper_quartile(counts: np.ndarray) -> tuple[int, int, int]:
    """Of a sample given as its histogram ``counts`` (256,) over 0 … 255 DN: k, one more than
    its upper quartile (the value at sorted position 3 n // 4); how many samples are at k or
    above; and n."""
    size = counts.sum()
    rank = (3 * size) // 4
    seen = 0
    for value in range(256):
        seen += counts[value]
        if seen > rank:
            return value + 1, size - seen, size
    return 256, 0, size


@njit(cache=True, nogil=True)
def measure_lines(
    difference: np.ndarray,
    clip: np.ndarray,
    column: np.ndarray,
    inside: np.ndarray | None,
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
    or None for the whole image (as for :func:`subtract_rows`).
    """
    height, width = difference.shape
    half = (len(smoothing) - 1) // 2
    middle = np.full(height, np.nan)
    stripe_width = np.full(height, np.nan)
    clipped = np.zeros(height, np.bool_)
    run_start = column.copy()
    run_stop = column.copy()
    by_reach = _weights_by_reach(smoothing)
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
        weights = by_reach[reach]
        # A clipped core is a plateau whose first pixel the brightest-pixel search lands on;
        # its middle is where the stripe's centre lies.
        if clip[line, c] >= saturation_dn:
            clipped[line] = True
            while run_start[line] > 0 and clip[line, run_start[line] - 1] >= saturation_dn:
                run_start[line] -= 1
            while run_stop[line] < width - 1 and clip[line, run_stop[line] + 1] >= saturation_dn:
                run_stop[line] += 1
            c = (run_start[line] + run_stop[line]) // 2
        top = _profile(difference, weights, first, last, c)
        level = 0.5 * top
        # The half-maximum crossings, each interpolated between the last sample above the
        # level and the first at or below it; a stripe cut by the edge of the image or of the
        # region has none there.
        left = c
        while left > 0 and _profile(difference, weights, first, last, left - 1) > level:
            left -= 1
            if c - left > max_width_px:
                break
        right = c
        while right < width - 1 and _profile(difference, weights, first, last, right + 1) > level:
            right += 1
            if right - c > max_width_px:
                break
        if right - left > max_width_px:
            reason[line] = REJECT_TOO_WIDE
            continue
        if left == 0 or right == width - 1:
            reason[line] = REJECT_BAD_FIT
            continue
        if inside is not None and not (inside[line, left - 1] and inside[line, right + 1]):
            reason[line] = REJECT_BAD_FIT
            continue
        inner = _profile(difference, weights, first, last, left)
        outer = _profile(difference, weights, first, last, left - 1)
        left_cross = left - (inner - level) / (inner - outer)
        inner = _profile(difference, weights, first, last, right)
        outer = _profile(difference, weights, first, last, right + 1)
        right_cross = right + (inner - level) / (inner - outer)
        stripe_width[line] = right_cross - left_cross
        middle[line] = 0.5 * (left_cross + right_cross)
        threshold = max(ambiguity_ratio * top, weak_dn)
        if _second_peak(difference, weights, line, first, last, left, right, threshold, dip_ratio):
            reason[line] = REJECT_AMBIGUOUS
    return middle, stripe_width, clipped, run_start, run_stop


@njit(cache=True, nogil=True)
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
    scratch = np.empty((3, 6, 6))  # the Gaussian fit's equations and factor
    by_reach = _weights_by_reach(smoothing)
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
            weights = by_reach[reach]
            mass = 0.0
            moment = 0.0
            for x in range(start, stop + 1):
                value = _profile(difference, weights, first, last, x)
                mass += value
                moment += value * x
            centre[line] = moment / mass
    return centre


@njit(cache=True, inline="always")
def _second_peak(difference, weights, line, first, last, left, right, threshold, dip_ratio):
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
        # A plain maximum over the side's raw bytes, which the compiler vectorises.
        side = difference[line, :left] if step < 0 else difference[line, right + 1 :]
        brightest = np.uint8(0)
        for x in range(len(side)):
            brightest = max(brightest, side[x])
        if brightest < threshold:
            continue
        lowest = np.inf
        for x in range(start, stop, step):
            value = _profile(difference, weights, first, last, x)
            if value >= threshold and lowest <= dip_ratio * value:
                return True
            lowest = min(lowest, value)
    return False


@njit(cache=True, inline="always")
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
    lies in, so that a wide stripe's samples lie evenly about it. ``scratch`` is (3, 6, 6)
    float64 working space.
    """
    width = difference.shape[1]
    half = (len(smoothing) - 1) // 2
    if run_start < 0:
        reach = max(reach_widths * full_width, 1.0)
    else:  # a clipped core is read off its flanks: out past half maximum, two samples at least
        reach = max(full_width, 0.5 * (run_stop - run_start) + 2.0)
    span = int(math.floor(reach))
    normal, lower = scratch[0], scratch[1]
    right_side, solution = scratch[2, 0], scratch[2, 1]
    vertex = np.nan
    for _attempt in range(2):
        if anchor < 1 or anchor > width - 2:
            return np.nan, REJECT_BAD_FIT
        # s_ij and t_ij: the weighted sums of x^i y^j (i + j <= 4) and of log I x^i y^j
        # (i + j <= 2), from each line's weighted moments of x and of log I times x.
        s00 = s01 = s02 = s03 = s04 = s10 = s11 = s12 = s13 = s20 = s21 = s22 = 0.0
        s30 = s31 = s40 = t00 = t01 = t02 = t10 = t11 = t20 = 0.0
        below = above = 0
        for other in range(first, last + 1):
            m0 = m1 = m2 = m3 = m4 = r0 = r1 = r2 = 0.0
            for column in range(max(0, anchor - span), min(width - 1, anchor + span) + 1):
                x = float(column - anchor)
                if clip[other, column] >= saturation_dn:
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
            y = float(other - line)
            y2 = y * y
            w = smoothing[other - line + half]
            s00 += w * m0
            s01 += w * m0 * y
            s02 += w * m0 * y2
            s03 += w * m0 * y2 * y
            s04 += w * m0 * y2 * y2
            s10 += w * m1
            s11 += w * m1 * y
            s12 += w * m1 * y2
            s13 += w * m1 * y2 * y
            s20 += w * m2
            s21 += w * m2 * y
            s22 += w * m2 * y2
            s30 += w * m3
            s31 += w * m3 * y
            s40 += w * m4
            t00 += w * r0
            t01 += w * r0 * y
            t02 += w * r0 * y2
            t10 += w * r1
            t11 += w * r1 * y
            t20 += w * r2
        # The normal equations of the basis 1, x, x², y, x y, y² (upper triangle).
        normal[0, 0], normal[0, 1], normal[0, 2] = s00, s10, s20
        normal[0, 3], normal[0, 4], normal[0, 5] = s01, s11, s02
        normal[1, 1], normal[1, 2], normal[1, 3] = s20, s30, s11
        normal[1, 4], normal[1, 5] = s21, s12
        normal[2, 2], normal[2, 3], normal[2, 4], normal[2, 5] = s40, s21, s31, s22
        normal[3, 3], normal[3, 4], normal[3, 5] = s02, s12, s03
        normal[4, 4], normal[4, 5], normal[5, 5] = s22, s13, s04
        right_side[0], right_side[1], right_side[2] = t00, t10, t20
        right_side[3], right_side[4], right_side[5] = t01, t11, t02
        if run_start >= 0 and (below == 0 or above == 0):
            return np.nan, REJECT_SATURATED
        # With a single line (or all neighbours dark) the y terms have no data: fit x alone.
        # Each size is a constant, so that the inlined solver's loops are unrolled for it.
        if first < last:
            solved = _solve_symmetric(normal, right_side, 6, lower, solution)
        else:
            solved = _solve_symmetric(normal, right_side, 3, lower, solution)
        if not solved or not solution[2] < 0:
            return np.nan, REJECT_BAD_FIT
        offset = -solution[1] / (2.0 * solution[2])
        vertex = anchor + offset
        if abs(offset) <= 0.5:
            break
        anchor = int(math.floor(vertex + 0.5))
    return vertex, REJECT_OK


@njit(cache=True, inline="always")
def _solve_symmetric(normal, right_side, size, lower, solution):
    """Solve the first ``size`` normal equations (upper triangle of ``normal`` filled) into
    ``solution`` by the square-root-free Cholesky factorisation L D Lᵀ; False when they are
    not positive definite (too few samples). ``lower`` is working space: below its diagonal
    L times D, on it 1 / D, so that no square root and one division per pivot are taken."""
    for i in range(size):
        for j in range(i):
            total = normal[j, i]
            for k in range(j):
                total -= lower[i, k] * lower[j, k] * lower[k, k]
            lower[i, j] = total
        total = normal[i, i]
        for k in range(i):
            total -= lower[i, k] * lower[i, k] * lower[k, k]
        if not total > 1e-12 * normal[0, 0]:
            return False
        lower[i, i] = 1.0 / total
    for i in range(size):
        total = right_side[i]
        for k in range(i):
            total -= lower[i, k] * lower[k, k] * solution[k]
        solution[i] = total
    for i in range(size - 1, -1, -1):
        total = solution[i]
        for k in range(i + 1, size):
            total -= lower[k, i] * solution[k]
        solution[i] = total * lower[i, i]
    return True


@njit(cache=True, nogil=True)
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
