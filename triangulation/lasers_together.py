"""The stripes of a frame taken with every laser on together, told apart laser by laser.

A frame lit by all the lasers at once (laser -2 in a session) holds up to one stripe per laser
on each scan line. They are found, then each line found is given to one laser or dropped:

1. **Found.** The stripe extraction runs once per laser over the union of the lasers' image
   regions, each time with the lines found before masked out (within 1.5 widths and 2 px of
   their centre, or of the peak of a line seen but rejected). Its ambiguity test is off: the
   other stripes on a line are no reflection.
2. **Hypotheses.** A line may be laser l's where its pixel lies in l's image region (where the
   calibration gives one) and its ray meets l's plane in front of the camera at an incidence
   the triangulation accepts; each hypothesis is a point on that plane.
3. **Agreement.** With two cameras, a line's point on plane l is checked against the other
   camera's lines on the same plane by the cross-check's fan angle and range
   (``triangulation.consistency``): a wrong plane puts the two cameras' rays through one
   surface point at two different places on it, the right plane at one. A line that exactly
   one plane explains so is that laser's.
4. **Region.** A line with a single hypothesis is that laser's.
5. **Order.** At equal depth the lasers' stripes follow each other along a scan line in an
   order fixed by the calibration, where it is the same at every depth of ``ORDER_DEPTHS_MM``;
   a line still open takes the one hypothesis that keeps that order with the lines of its scan
   line already given, each laser once per scan line. A depth step between two surfaces can
   reverse the order, which is why it only decides what the other cues leave open.
6. **Continuity.** The lines of one stripe segment (linked scan line to scan line, ending
   where two stripes meet) take the laser that at least ``SEGMENT_MAJORITY`` of its given
   lines have.

What is left is dropped as ambiguous between lasers. Each laser's stripe is then extracted
again with the normal settings, only round the lines given to it, and triangulated as a
frame of that laser alone would be, the cross-check included.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from stripescan.calibration.laser_imaging import Intensity
from stripescan.calibration.planes import Plane, points_on_plane
from stripescan.calibration.rig_calibration import RigCalibration
from stripescan.triangulation.consistency import CONFIRMED, cross_check
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import (
    REJECT_NO_PEAK,
    REJECT_OUTSIDE,
    Stripe,
    StripeSettings,
    extract_stripe,
)
from stripescan.utils.transforms import transform_points

# Depths (mm, camera frame) at which the lasers' order along a scan line is read: a camera
# whose order differs between them gets none.
ORDER_DEPTHS_MM = (250.0, 600.0, 1500.0, 4000.0)
UNLABELLED = -1
SEGMENT_MAJORITY = 0.75  # the share of a segment's given lines that decides its laser
_MASK_WIDTHS = 1.5  # a found line masks this many widths either side of its centre...
_MASK_MARGIN_PX = 2.0  # ...and this many pixels more


@dataclass(frozen=True, eq=False)
class FoundLines:
    """The stripe lines found in one camera's frame with all lasers on.

    Per line found (N): ``line`` the scan line, ``centre`` its sub-pixel position along it
    (px), ``width`` its full width at half maximum (px), and ``points`` (N, L, 3) its ray's
    point on each of the rig's L laser planes in the sensor frame (mm), nan where that laser
    is no hypothesis.
    """

    camera: int
    line: np.ndarray
    centre: np.ndarray
    width: np.ndarray
    points: np.ndarray

    @property
    def hypotheses(self) -> np.ndarray:
        """(N, L) bool: which lasers each line may be."""
        return np.isfinite(self.points[:, :, 0])


def told_apart(
    stripes: RigStripes,
    views: Sequence[tuple[str, np.ndarray, np.ndarray | None]],
    *,
    min_incidence_deg: float,
    angle_tolerance_deg: float,
    range_tolerance_mm: float,
) -> tuple[list[list[Stripe]], Counter[str]]:
    """The stripes of one sweep's frames with every laser on, ``views`` holding (camera,
    frame, ambient frame or None) per camera: per view, per laser of the rig, its
    :func:`labelled_stripes`; and the :func:`label_lines` counts."""
    rig = stripes.rig
    found = [
        find_lines(stripes, image, ambient, camera, min_incidence_deg)
        for camera, image, ambient in views
    ]
    labels, decided = label_lines(
        found,
        rig,
        [laser_order(rig, lines.camera) for lines in found],
        angle_tolerance_deg=angle_tolerance_deg,
        range_tolerance_mm=range_tolerance_mm,
        link_px=stripes.settings.link_px,
    )
    per_view = [
        labelled_stripes(stripes, image, ambient, lines, label)
        for (_, image, ambient), lines, label in zip(views, found, labels, strict=True)
    ]
    return per_view, decided


def find_lines(
    stripes: RigStripes,
    image: np.ndarray,
    ambient: np.ndarray | None,
    camera: str,
    min_incidence_deg: float,
) -> FoundLines:
    """The lines of every laser's stripe in ``camera``'s frame ``image`` (taken with all the
    rig's lasers on) against its ambient frame, with each line's hypotheses."""
    rig = stripes.rig
    shape = image.shape[:2]
    regions = [stripes.region(camera, laser.id, shape) for laser in rig.lasers]
    allowed = None if any(r is None for r in regions) else np.logical_or.reduce(regions)
    settings = replace(stripes.settings, ambiguity_ratio=math.inf)
    open_region = np.ones(shape, bool) if allowed is None else allowed.copy()
    found: list[Stripe] = []
    for _ in rig.lasers:
        stripe = _extract(stripes, image, ambient, open_region, settings)
        found.append(stripe)
        _mask_found(open_region, stripe, rig.stripe_orientation)
    pixels = np.vstack([s.pixels() for s in found])
    k = rig.camera(camera)
    return FoundLines(
        camera=k,
        line=np.concatenate([s.lines() for s in found]),
        centre=np.concatenate([s.centre[s.valid] for s in found]),
        width=np.concatenate([s.width[s.valid] for s in found]),
        points=_hypotheses(rig, k, pixels, regions, min_incidence_deg),
    )


def labelled_stripes(
    stripes: RigStripes,
    image: np.ndarray,
    ambient: np.ndarray | None,
    found: FoundLines,
    label: np.ndarray,
) -> list[Stripe]:
    """Per laser of the rig, its stripe in the frame, extracted as in a frame of that laser
    alone but only round the lines :func:`label_lines` gave it (within 1.5 widths and 2 px):
    so each line is read with its own stripe's neighbours, as the extraction's smoothing
    along the stripe and its tracing of segments expect. A line where the laser was given no
    line has no peak of it (``REJECT_NO_PEAK``)."""
    rig = stripes.rig
    result = []
    for index in range(len(rig.lasers)):
        mine = label == index
        region = np.zeros(image.shape[:2], bool)
        along = region if rig.stripe_orientation == "vertical" else region.T
        first, last = _span(along.shape[1], found.centre[mine], found.width[mine])
        _set_spans(along, found.line[mine], first, last, True)
        stripe = _extract(stripes, image, ambient, region, stripes.settings)
        stripe.reason[stripe.reason == REJECT_OUTSIDE] = REJECT_NO_PEAK
        result.append(stripe)
    return result


def _extract(
    stripes: RigStripes,
    image: np.ndarray,
    ambient: np.ndarray | None,
    region: np.ndarray,
    settings: StripeSettings,
) -> Stripe:
    """The stripe in ``region`` of a frame lit by all of ``stripes``' rig's lasers."""
    rig = stripes.rig
    return extract_stripe(
        image,
        ambient,
        orientation=rig.stripe_orientation,
        settings=settings,
        region=region,
        intensity=_common_intensity(rig),
    )


def _common_intensity(rig: RigCalibration) -> Intensity:
    """The one intensity all the rig's lasers are read in: lit together, they share a frame."""
    intensities = {laser.intensity for laser in rig.lasers}
    if len(intensities) != 1:
        raise ValueError(
            f"rig {rig.name!r}: lasers lit together must share one intensity, found "
            f"{sorted(repr(i.to_yaml()) for i in intensities)}"
        )
    return intensities.pop()


def _mask_found(region: np.ndarray, stripe: Stripe, orientation: str) -> None:
    """Take out of ``region`` (H, W bool) the neighbourhood of each line ``stripe`` found or
    saw (its centre, else its peak), so the next search finds the next stripe."""
    seen = stripe.valid | ((stripe.reason != REJECT_NO_PEAK) & (stripe.reason != REJECT_OUTSIDE))
    at = np.where(stripe.valid, stripe.centre, stripe.peak_at)[seen]
    along = region if orientation == "vertical" else region.T
    first, last = _span(along.shape[1], at, stripe.width[seen])
    _set_spans(along, stripe.line[seen], first, last, False)


def _span(size: int, at: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first and one-past-last positions (px) of the neighbourhood of lines at ``at``
    (px) of ``width`` (FWHM px, nan: none measured) on scan lines ``size`` px long."""
    reach = _MASK_WIDTHS * np.nan_to_num(width, nan=0.0) + _MASK_MARGIN_PX
    first = np.clip(np.ceil(at - reach), 0, size).astype(np.int64)
    last = np.clip(np.floor(at + reach) + 1, 0, size).astype(np.int64)
    return first, last


@njit(cache=True)
def _set_spans(mask, lines, first, last, value):
    """mask[lines[i], first[i]:last[i]] = value for every i."""
    for i in range(len(lines)):
        mask[lines[i], first[i] : last[i]] = value


def _hypotheses(
    rig: RigCalibration,
    k: int,
    pixels: np.ndarray,
    regions: Sequence[np.ndarray | None],
    min_incidence_deg: float,
) -> np.ndarray:
    """(N, L, 3) the points (sensor frame, mm) where the rays of camera ``k``'s ``pixels`` (N,
    2) meet each laser plane, nan where the pixel is outside that laser's region or its ray
    cannot meet the plane."""
    camera = rig.cameras[k]
    T_sensor_cam = rig.T_sensor_cam[k]
    points = np.full((len(pixels), len(rig.lasers), 3), np.nan)
    at = np.rint(pixels).astype(np.int64)
    for index, (laser, region) in enumerate(zip(rig.lasers, regions, strict=True)):
        on = points_on_plane(pixels, camera, Plane.of(laser, T_sensor_cam), min_incidence_deg)
        if region is not None:
            on[~region[at[:, 1], at[:, 0]]] = np.nan
        points[:, index] = transform_points(T_sensor_cam, on)
    return points


@lru_cache(maxsize=8)
def laser_order(rig: RigCalibration, k: int) -> np.ndarray | None:
    """The rank (L,) of each laser's stripe along camera ``k``'s middle scan line at equal
    depth, read at the depths of ``ORDER_DEPTHS_MM`` where every plane is in view; None where
    it differs between them or fewer than two such depths remain. (Cached per rig, which
    hashes by identity.)"""
    camera = rig.cameras[k]
    if rig.stripe_orientation == "vertical":
        along = np.arange(camera.width, dtype=np.float64)
        pixels = np.column_stack((along, np.full_like(along, (camera.height - 1) / 2)))
    else:
        along = np.arange(camera.height, dtype=np.float64)
        pixels = np.column_stack((np.full_like(along, (camera.width - 1) / 2), along))
    depths = [
        points_on_plane(pixels, camera, Plane.of(laser, rig.T_sensor_cam[k]), 0.0)[:, 2]
        for laser in rig.lasers
    ]
    ranks = []
    for depth in ORDER_DEPTHS_MM:
        positions = []
        for z in depths:
            gap = np.abs(np.nan_to_num(z, nan=np.inf) - depth)
            nearest = int(np.argmin(gap))
            if not gap[nearest] <= 0.05 * depth:  # the plane is out of view at that depth
                break
            positions.append(along[nearest])
        else:
            ranks.append(np.argsort(np.argsort(positions)))
    if len(ranks) < 2 or any(not np.array_equal(rank, ranks[0]) for rank in ranks):
        return None
    return ranks[0]


def label_lines(
    found: Sequence[FoundLines],
    rig: RigCalibration,
    orders: Sequence[np.ndarray | None],
    *,
    angle_tolerance_deg: float,
    range_tolerance_mm: float,
    link_px: float,
) -> tuple[list[np.ndarray], Counter[str]]:
    """Per camera's FoundLines, the index into ``rig.lasers`` (N,) each line is given to
    (UNLABELLED where none), and how many lines each cue decided (``agreement``, ``region``,
    ``order``, ``continuity``) or left (``ambiguous``: more than one laser could be it;
    ``no plane``: no laser's could). ``orders`` holds each camera's :func:`laser_order`.

    A laser claimed by two lines of one scan line through the other camera's agreement is
    claimed wrongly by one of them (where one surface hides another from this camera, a
    wrong plane can meet a point the other camera sees lit): both are left to the order.
    Last, the lines of one stripe segment (on neighbouring scan lines, their centres within
    ``link_px``, see :func:`_segments`) are one laser's: a segment takes the laser most of
    its lines were given, where at least ``SEGMENT_MAJORITY`` of them were.
    """
    labels = [np.full(len(f.line), UNLABELLED) for f in found]
    decided: Counter[str] = Counter()
    agreed = [np.zeros(len(f.line), bool) for f in found]
    if len(found) == 2:
        confirmed = _confirmed(found, rig, angle_tolerance_deg, range_tolerance_mm)
        for label, hits, agree in zip(labels, confirmed, agreed, strict=True):
            agree[:] = hits.sum(axis=1) == 1
            label[agree] = np.argmax(hits[agree], axis=1)
    for lines, label, agree, order in zip(found, labels, agreed, orders, strict=True):
        hypotheses = lines.hypotheses
        single = hypotheses.sum(axis=1) == 1
        label[single] = np.argmax(hypotheses[single], axis=1)
        _reopen_claimed_twice(lines.line, label, agree & ~single)
        decided["agreement"] += int(np.count_nonzero(agree & ~single & (label != UNLABELLED)))
        decided["region"] += int(np.count_nonzero(single))
        if order is not None:
            decided["order"] += _by_order(lines, label, order, agree & ~single)
        decided["continuity"] += _by_continuity(lines, label, link_px)
        some = hypotheses.any(axis=1)
        decided["ambiguous"] += int(np.count_nonzero((label == UNLABELLED) & some))
        decided["no plane"] += int(np.count_nonzero(~some))
    return labels, decided


def _confirmed(
    found: Sequence[FoundLines],
    rig: RigCalibration,
    angle_tolerance_deg: float,
    range_tolerance_mm: float,
) -> list[np.ndarray]:
    """Per camera (N, L) bool: the hypotheses the other camera confirms."""
    confirmed = [np.zeros(f.hypotheses.shape, bool) for f in found]
    a, b = found
    for index, laser in enumerate(rig.lasers):
        in_a, in_b = a.hypotheses[:, index], b.hypotheses[:, index]
        verdict_a, verdict_b = cross_check(
            a.points[in_a, index],
            b.points[in_b, index],
            laser,
            angle_tolerance_deg=angle_tolerance_deg,
            range_tolerance_mm=range_tolerance_mm,
        )
        confirmed[0][in_a, index] = verdict_a == CONFIRMED
        confirmed[1][in_b, index] = verdict_b == CONFIRMED
    return confirmed


def _reopen_claimed_twice(line: np.ndarray, label: np.ndarray, doubtful: np.ndarray) -> None:
    """Where a laser is given to more than one line of a scan line, take it back from those
    of them that are ``doubtful`` (in place, on ``label``)."""
    given = np.flatnonzero(label != UNLABELLED)
    pairs = np.column_stack((line[given], label[given]))
    _, inverse, counts = np.unique(pairs, axis=0, return_inverse=True, return_counts=True)
    twice = given[counts[inverse.ravel()] > 1]
    label[twice[doubtful[twice]]] = UNLABELLED


def _by_order(lines: FoundLines, label: np.ndarray, order: np.ndarray, doubtful: np.ndarray) -> int:
    """Give the open lines of each scan line their lasers where exactly one choice among
    their hypotheses puts every line of the scan line in ``order``, each laser once; where no
    choice does, the ``doubtful`` lines' lasers are chosen again too (in place, on
    ``label``). Returns how many lines were given a laser or had theirs changed."""
    hypotheses = lines.hypotheses
    given = 0
    open_lines = (label == UNLABELLED) & hypotheses.any(axis=1)
    for line in np.unique(lines.line[open_lines]):
        on_line = np.flatnonzero(lines.line == line)
        on_line = on_line[np.argsort(lines.centre[on_line])]
        fitting = _in_order(hypotheses[on_line], label[on_line], order)
        if not fitting:
            kept = np.where(doubtful[on_line], UNLABELLED, label[on_line])
            fitting = _in_order(hypotheses[on_line], kept, order)
        if len(fitting) == 1:
            chosen = np.array(fitting[0])
            given += int(np.count_nonzero(chosen != label[on_line]))
            label[on_line] = chosen
    return given


def _in_order(hypotheses: np.ndarray, label: np.ndarray, order: np.ndarray) -> list[tuple]:
    """Every choice of lasers for lines (sorted along their scan line) that keeps ``label``
    where it is set, takes a hypothesis elsewhere, and ranks strictly in ``order``."""
    rank = order.tolist()
    choices = [
        [int(given)] if given != UNLABELLED else np.flatnonzero(possible).tolist()
        for given, possible in zip(label.tolist(), hypotheses, strict=True)
    ]
    return [
        chosen
        for chosen in itertools.product(*choices)
        if all(rank[a] < rank[b] for a, b in itertools.pairwise(chosen))
    ]


def _by_continuity(lines: FoundLines, label: np.ndarray, link_px: float) -> int:
    """Give every line of a stripe segment the laser at least ``SEGMENT_MAJORITY`` of its
    given lines have (in place, on ``label``); returns how many lines were given a laser or
    had theirs changed."""
    segment = _segments(lines.line, lines.centre, link_px)
    given = label != UNLABELLED
    segments = segment.max() + 1 if len(segment) else 0
    votes = np.zeros((segments, label.max() + 1 if given.any() else 1), np.int64)
    np.add.at(votes, (segment[given], label[given]), 1)
    total = votes.sum(axis=1)
    winner = np.argmax(votes, axis=1)
    decisive = (total > 0) & (votes.max(axis=1) >= SEGMENT_MAJORITY * total)
    possible = lines.hypotheses[np.arange(len(label)), winner[segment]]
    change = decisive[segment] & possible & (label != winner[segment])
    label[change] = winner[segment][change]
    return int(np.count_nonzero(change))


def _segments(line: np.ndarray, centre: np.ndarray, link_px: float) -> np.ndarray:
    """(N,) the stripe segment of each line: a line and one on the scan line before are
    joined when each is the other's only line there within ``link_px`` (connected
    components), so that where two stripes meet or cross, their segments end rather than
    join."""
    count = len(line)
    if count == 0:
        return np.zeros(0, np.int64)
    order = np.lexsort((centre, line))
    sorted_line, sorted_centre = line[order], centre[order]
    starts = np.searchsorted(sorted_line, sorted_line - 1, side="left")
    stops = np.searchsorted(sorted_line, sorted_line - 1, side="right")
    before = np.full(count, -1)  # each line's one near line on the scan line before
    near_before = np.zeros(count, np.int64)
    for offset in range(int((stops - starts).max(initial=0))):
        previous = starts + offset
        near = previous < stops
        near[near] = np.abs(sorted_centre[previous[near]] - sorted_centre[near]) <= link_px
        near_before += near
        before[near] = previous[near]
    near_after = np.bincount(before[before >= 0], minlength=count)
    linked = np.flatnonzero((near_before == 1) & (near_after[np.maximum(before, 0)] == 1))
    graph = coo_matrix((np.ones(len(linked)), (linked, before[linked])), shape=(count, count))
    _, component = connected_components(graph, directed=False)
    segment = np.empty(count, np.int64)
    segment[order] = component
    return segment
