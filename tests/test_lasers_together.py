"""Telling apart the stripes of a frame lit by every laser at once: the cues one by one, on
lines placed by hand and on the fixture rig's geometry."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from stripescan.calibration.laser_imaging import Intensity
from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.triangulation.lasers_together import (
    UNLABELLED,
    FoundLines,
    _segments,
    find_lines,
    label_lines,
    laser_order,
    told_apart,
)
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import StripeSettings
from tests.conftest import SESSIONS

RIG = load_rig_calibration(SESSIONS / "fig10" / "calibration" / "rig.yaml")
TOLERANCES = {"angle_tolerance_deg": 1.0, "range_tolerance_mm": 5.0, "link_px": 2.0}


def lines(line, centre, hypotheses) -> FoundLines:
    """One camera's found lines with the lasers each may be (a point of 0 where it may, nan
    where not)."""
    may = np.asarray(hypotheses, bool)
    points = np.where(may[:, :, None], 0.0, np.nan) * np.ones(3)
    count = len(line)
    return FoundLines(0, np.asarray(line), np.asarray(centre, float), np.ones(count), points)


def test_the_fixture_rigs_lasers_keep_their_order_along_a_row_at_every_depth():
    # Fanned from a line 112 mm behind the sensor, the planes never cross in front of it.
    for k in (0, 1):
        assert laser_order(RIG, k).tolist() == [0, 1, 2]


def test_planes_that_cross_in_view_have_no_order():
    # All three turned about the line x = 0, z = 800 mm (sensor frame), as a turntable
    # scanner's planes meet at its axis: their order along a row reverses there.
    crossing = replace(
        RIG,
        lasers=tuple(
            replace(laser, offset_mm=float(laser.normal[2] * 800.0)) for laser in RIG.lasers
        ),
    )
    assert laser_order(crossing, 0) is None and laser_order(crossing, 1) is None


def test_the_order_gives_each_line_of_a_row_the_one_laser_that_keeps_it():
    # Row 5: three lines any laser could be; row 6: line at 400 only laser 0's (its region),
    # the other laser 0's or 1's; row 7: two lines, each 0's, 1's or 2's — three orders fit.
    # No two lines of neighbouring rows are near enough to be one stripe's.
    found = lines(
        [5, 5, 5, 6, 6, 7, 7],
        [300, 100, 200, 400, 500, 150, 250],
        [[1, 1, 1]] * 3 + [[1, 0, 0], [1, 1, 0]] + [[1, 1, 1]] * 2,
    )
    (label,), decided = label_lines([found], RIG, [np.array([0, 1, 2])], **TOLERANCES)
    assert label.tolist() == [2, 0, 1, 0, 1, UNLABELLED, UNLABELLED]
    assert decided == Counter(region=1, order=4, ambiguous=2)
    (label,), decided = label_lines([found], RIG, [None], **TOLERANCES)
    assert label.tolist() == [UNLABELLED] * 3 + [0] + [UNLABELLED] * 3
    assert decided == Counter(region=1, ambiguous=6)


def test_a_segment_takes_the_laser_most_of_its_lines_were_given():
    # Rows 0-19 of one straight stripe: rows 0-15 only laser 1's, 16-19 laser 1's or 2's.
    found = lines(np.arange(20), np.full(20, 50.0), [[0, 1, 0]] * 16 + [[0, 1, 1]] * 4)
    (label,), decided = label_lines([found], RIG, [None], **TOLERANCES)
    assert label.tolist() == [1] * 20 and decided["continuity"] == 4


def test_segments_end_where_two_stripes_meet_rather_than_join():
    # Two stripes crossing at row 20 (centres 100 + row and 140 - row px).
    rows = np.arange(41)
    line = np.concatenate([rows, rows])
    centre = np.concatenate([100.0 + rows, 140.0 - rows])
    stripe = np.repeat([0, 1], len(rows))
    segment = _segments(line, centre, link_px=2.0)
    for s in np.unique(segment):
        assert len(np.unique(stripe[segment == s])) == 1, s
    # Away from the crossing each stripe is one segment.
    assert len(np.unique(segment[(stripe == 0) & (line < 17)])) == 1
    assert len(np.unique(segment[(stripe == 1) & (line > 23)])) == 1


def test_lasers_of_different_colours_cannot_share_one_frame():
    red = Intensity((0.0, 0.0, 1.0))
    rig = replace(RIG, lasers=(replace(RIG.lasers[0], intensity=red), *RIG.lasers[1:]))
    image = np.zeros((480, 640), np.uint8)
    with pytest.raises(ValueError, match="lasers lit together must share one intensity"):
        find_lines(RigStripes(rig, StripeSettings()), image, None, "cam0", 5.0)


def test_a_frame_lit_by_some_of_the_rigs_lasers_is_read_for_those_alone():
    stripes = RigStripes(RIG, StripeSettings())
    some = stripes.only([2, 0])
    assert [laser.id for laser in some.rig.lasers] == [0, 2] and stripes.only((0, 2)) is some
    assert laser_order(some.rig, 0).tolist() == [0, 1]


def test_frames_with_nothing_lit_give_no_lines():
    dark = np.zeros((480, 640), np.uint8)
    per_view, decided = told_apart(
        RigStripes(RIG, StripeSettings()),
        [("cam0", dark, dark), ("cam1", dark, None)],
        min_incidence_deg=5.0,
        angle_tolerance_deg=1.0,
        range_tolerance_mm=5.0,
    )
    assert [[stripe.valid.sum() for stripe in view] for view in per_view] == [[0] * 3] * 2
    assert sum(decided.values()) == 0
