"""Sub-pixel stripe extraction: accuracy on synthetic stripes, against the simulator's truth and
on real FabScanPi frames; the rejections; the noise estimate; the Stripe's coordinates.

The helpers that score a method on each data set are shared with benchmarks/bench_stripes.py.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st

from stripescan.drivers.session import SessionReader
from stripescan.triangulation.stripes import (
    METHODS,
    REJECT_AMBIGUOUS,
    REJECT_BAD_FIT,
    REJECT_NAMES,
    REJECT_NO_PEAK,
    REJECT_OK,
    REJECT_PARTLY_LIT,
    REJECT_SATURATED,
    REJECT_TOO_WIDE,
    StripeSettings,
    extract_stripe,
    noise_sigma,
    steger_sigma_px,
)
from tests.conftest import SESSIONS
from tests.helpers.fabscan import (
    FABSCAN_OFF_BOARD,
    fabscan_frames,
    needs_fabscan,
)
from tests.helpers.stripe_scores import (
    AMPLITUDES_DN,
    MODERATE_SNR,
    NARROW_PX,
    WIDE_PX,
    curve_residual,
    fixture_frames,
    fixture_scores,
    sweep_errors,
)
from tests.helpers.synthetic_stripes import render_stripe, sweep_frames

# --- synthetic stripes ------------------------------------------------------------------------


def expected_valid(method: str, sigmas: tuple[float, ...], height: int = 200) -> float:
    """The valid fraction of clean sweep frames of these stripe sigmas (px, one frame per sigma
    and amplitude): all rows, but Steger's kernel leaves out its radius at each end, three of
    its sigmas, which follow the stripe's width."""
    if method != "steger":
        return 1.0
    settings = StripeSettings(method=method)
    full_width = [2 * np.sqrt(2 * np.log(2)) * np.sqrt(s**2 + 1 / 12) for s in sigmas]
    radius = [np.ceil(3 * steger_sigma_px(w, settings)) for w in full_width]
    return float(np.mean([1.0 - 2 * r / height for r in radius]))


@pytest.mark.parametrize(("method", "rms"), [("com", 0.02), ("gaussian", 0.02), ("steger", 0.012)])
def test_noiseless_stripes_are_found_to_the_quantisation(method, rms):
    """Measured 0.013 (com), 0.016 (gaussian), 0.009 (steger) px: 8-bit rounding alone moves a
    wide, faint stripe's three-point fit by up to 0.1 px."""
    errors, valid = sweep_errors(
        sweep_frames(NARROW_PX + WIDE_PX, AMPLITUDES_DN, None), StripeSettings(method=method)
    )
    assert valid == pytest.approx(expected_valid(method, NARROW_PX + WIDE_PX))
    assert np.sqrt(np.mean(errors**2)) < rms
    assert abs(np.mean(errors)) < 0.002


@pytest.mark.parametrize(
    ("method", "sigmas", "bound"),
    [
        ("gaussian", NARROW_PX + WIDE_PX, 0.05),
        ("steger", NARROW_PX + WIDE_PX, 0.05),
        ("com", NARROW_PX + WIDE_PX, 0.1),
    ],
)
def test_moderate_noise_sweep_is_within_bound(method, sigmas, bound):
    """Peak SNR 40 over sub-pixel offsets [0, 1), amplitudes 60-200 DN and sigmas 0.8-3 px;
    measured 0.032 (gaussian), 0.020 (steger), 0.055 (com) px."""
    errors, valid = sweep_errors(
        sweep_frames(sigmas, AMPLITUDES_DN, MODERATE_SNR, seed=7), StripeSettings(method=method)
    )
    assert valid == pytest.approx(expected_valid(method, sigmas))
    assert np.sqrt(np.mean(errors**2)) < bound
    assert abs(np.mean(errors)) < 0.01


@pytest.mark.parametrize("slope", [0.5, 1.0, 2.0])
def test_steger_follows_a_tilted_stripe(slope):
    frame = render_stripe((160, 400), 60.3, 1.5, 150, slope=slope, snr=MODERATE_SNR, seed=2)
    stripe = extract_stripe(frame.laser, frame.ambient, settings=StripeSettings(method="steger"))
    errors = stripe.centre[stripe.valid] - frame.truth[stripe.valid]
    radius = 5  # ceil(3 * 1.5): the kernel does not fit on the first and last five rows
    assert np.all(stripe.reason[:radius] == REJECT_BAD_FIT)
    assert np.all(stripe.reason[-radius:] == REJECT_BAD_FIT)
    assert stripe.valid[radius:-radius].mean() > 0.98
    assert np.sqrt(np.mean(errors**2)) < 0.03


@hypothesis_settings(max_examples=25)
@given(
    centre=st.floats(12.0, 36.0),
    sigma=st.floats(0.8, 3.0),
    amplitude=st.floats(40.0, 220.0),
    shift=st.integers(-4, 4),  # keeps the com window and Steger's kernel inside the image
    method=st.sampled_from(METHODS),
)
def test_centres_move_with_the_stripe_and_follow_a_transpose(
    centre, sigma, amplitude, shift, method
):
    settings = StripeSettings(method=method)
    frame = render_stripe((24, 64), centre, sigma, amplitude, snr=30.0, seed=1)
    stripe = extract_stripe(frame.laser, frame.ambient, settings=settings)
    moved = extract_stripe(
        np.roll(frame.laser, shift, axis=1),
        np.roll(frame.ambient, shift, axis=1),
        settings=settings,
    )
    assert np.array_equal(moved.valid, stripe.valid)
    np.testing.assert_allclose(moved.centre, stripe.centre + shift, atol=1e-9)

    across = extract_stripe(
        frame.laser.T.copy(), frame.ambient.T.copy(), orientation="horizontal", settings=settings
    )
    assert np.array_equal(across.centre, stripe.centre, equal_nan=True)
    assert np.array_equal(across.reason, stripe.reason)
    np.testing.assert_array_equal(across.pixels(), stripe.pixels()[:, ::-1])


@pytest.mark.parametrize(("method", "bound"), [("gaussian", 0.04), ("steger", 0.04), ("com", 0.08)])
def test_white_noise_of_5_dn_on_a_150_dn_stripe(method, bound):
    """The requirement: the default method within 0.04 px RMS at noise sigma 5 DN in both
    frames, peak 150 DN, stripe sigma 1.5 px, over sub-pixel offsets [0, 1). One line alone
    cannot do better than about 0.06 px here (the Cramér-Rao bound of a Gaussian's centre);
    the lines either side of it carry the rest. Measured 0.035 (gaussian), 0.028 (steger),
    0.071 (com) px."""
    errors = []
    for seed in range(10):
        frame = render_stripe(
            (200, 48), 23.5 + 0.1 * seed, 1.5, 150.0, slope=1 / 200, noise_dn=5.0, seed=seed
        )
        stripe = extract_stripe(frame.laser, frame.ambient, settings=StripeSettings(method=method))
        assert stripe.valid[6:-6].all()
        errors.append(stripe.centre[stripe.valid] - frame.truth[stripe.valid])
    assert np.sqrt(np.mean(np.concatenate(errors) ** 2)) < bound


@pytest.mark.parametrize("sigma", [2.0, 4.0, 6.0])
def test_wide_stripes_are_read_by_the_defaults(sigma):
    """Stripes 5-14 px wide (FWHM) at SNR 40: the window and fit follow the width. Measured
    0.021, 0.025 and 0.029 px over the three methods."""
    errors = []
    for method in METHODS:
        frame = render_stripe((120, 96), 47.3, sigma, 150.0, slope=0.02, snr=40.0, seed=5)
        stripe = extract_stripe(frame.laser, frame.ambient, settings=StripeSettings(method=method))
        assert stripe.valid[20:-20].all(), method
        errors.append(stripe.centre[stripe.valid] - frame.truth[stripe.valid])
    assert np.sqrt(np.mean(np.concatenate(errors) ** 2)) < 0.05


@pytest.mark.parametrize("sigma", [1.0, 2.0, 3.0, 6.0])
def test_width_is_the_full_width_at_half_maximum(sigma):
    frame = render_stripe((100, 64), 31.2, sigma, 180, slope=0.01)
    stripe = extract_stripe(frame.laser, frame.ambient)
    # the imaged profile: the Gaussian widened by the pixel's own width (variance 1/12 px²)
    expected = 2 * np.sqrt(2 * np.log(2)) * np.sqrt(sigma**2 + 1 / 12)
    assert np.median(stripe.width) == pytest.approx(expected, rel=0.05)


# --- rejections -------------------------------------------------------------------------------


def test_an_empty_frame_has_no_peak_anywhere():
    frame = render_stripe((50, 80), 40.0, 1.2, 0.0, snr=None)
    stripe = extract_stripe(frame.laser, frame.ambient)
    assert np.all(stripe.reason == REJECT_NO_PEAK)
    assert np.all(np.isnan(stripe.centre)) and not stripe.valid.any()
    assert stripe.pixels().shape == (0, 2) and stripe.lines().shape == (0,)


def test_the_threshold_follows_the_noise():
    """A 12 DN stripe clears the 8 DN floor over 1 DN of noise, but not six noise sigmas when
    the difference's noise is near 6 DN."""
    quiet = render_stripe((80, 200), 100.0, 1.2, 12.0, snr=12.0, seed=3)
    assert extract_stripe(quiet.laser, quiet.ambient).valid.all()
    noisy = render_stripe((80, 200), 100.0, 1.2, 12.0, snr=2.0, seed=3)
    assert 4.5 < noise_sigma(cv2.subtract(noisy.ambient, noisy.laser)) < 7.0
    stripe = extract_stripe(noisy.laser, noisy.ambient)
    assert np.mean(stripe.reason == REJECT_NO_PEAK) > 0.95
    faint = render_stripe((80, 200), 100.0, 1.2, 6.0, snr=None)
    assert np.all(extract_stripe(faint.laser, faint.ambient).reason == REJECT_NO_PEAK)


def test_a_faint_run_is_kept_where_it_continues_a_strong_one():
    """Hysteresis: 6 DN clears the weak threshold (4 DN) but not the strong one (8 DN); rows at
    6 DN are kept where they continue a 20 DN stripe, and dropped where they stand alone."""
    strong = render_stripe((60, 80), 30.0, 1.2, 20.0)
    faint = render_stripe((60, 80), 30.0, 1.2, 6.0)
    laser = np.vstack((strong.laser[:20], faint.laser[20:]))
    stripe = extract_stripe(laser, np.vstack((strong.ambient[:20], faint.ambient[20:])))
    assert stripe.valid[1:-1].all()
    # the same faint rows, but a jump of more than link_px away from the strong ones
    shifted = render_stripe((60, 80), 50.0, 1.2, 6.0)
    apart = extract_stripe(np.vstack((strong.laser[:20], shifted.laser[20:])), faint.ambient)
    assert apart.valid[1:19].all() and np.all(apart.reason[20:] == REJECT_NO_PEAK)


def test_the_dim_end_row_of_a_cut_stripe_is_dropped():
    """Where a silhouette cuts the stripe, the first row past it is lit only by blur: at 40 %
    of the row before it, it is dropped; at the full peak, the stripe's end row is kept."""
    frame = render_stripe((60, 80), 30.0, 1.2, 100.0)
    for scale, expected in ((0.4, REJECT_PARTLY_LIT), (1.0, REJECT_OK)):
        laser = frame.ambient.copy()
        laser[:30] = frame.laser[:30]
        laser[30] = frame.ambient[30] + np.rint(scale * (frame.laser[30] - frame.ambient[30]))
        stripe = extract_stripe(laser, frame.ambient)
        assert stripe.reason[30] == expected, REJECT_NAMES[stripe.reason[30]]
        assert stripe.valid[1:30].all() and not stripe.valid[31:].any()


@pytest.mark.parametrize(("method", "bound"), [("gaussian", 0.03), ("com", 0.03), ("steger", 0.03)])
def test_a_clipped_core_is_located_and_flagged(method, bound):
    """600 DN of stripe over 100 DN of ambient: the laser frame clips at 255 over a plateau of
    3-5 px, while the difference (at most 155 DN) does not; every row is measured, its core
    flagged, on sub-pixel offsets over the frame's height. Measured 0.001 (gaussian), 0.002
    (com), 0.018 (steger) px."""
    frame = render_stripe((100, 80), 40.2, 1.5, 600.0, background_dn=100.0, slope=0.01)
    assert (frame.laser == 255).sum(axis=1).min() >= 3
    stripe = extract_stripe(frame.laser, frame.ambient, settings=StripeSettings(method=method))
    rows = slice(6, -6)  # clear of Steger's first and last rows
    assert stripe.valid[rows].all() and stripe.clipped[rows].all()
    errors = stripe.centre[rows] - frame.truth[rows]
    assert np.sqrt(np.mean(errors**2)) < bound
    # a single clipped pixel between unclipped neighbours is flagged and measured too
    narrow = render_stripe((40, 80), 40.0, 0.5, 300.0, background_dn=0.0)
    assert np.all((narrow.laser == 255).sum(axis=1) == 1)
    single = extract_stripe(narrow.laser, narrow.ambient, settings=StripeSettings(method=method))
    assert single.valid[rows].all() and single.clipped[rows].all()


def test_a_clipped_core_without_unclipped_flanks_is_saturated():
    """A plateau at 255 with hard edges has no sample that says where its peak was."""
    laser = np.zeros((20, 60), np.uint8)
    laser[:, 20:32] = 255
    stripe = extract_stripe(laser, None)
    assert np.all(stripe.reason == REJECT_SATURATED) and stripe.clipped.all()


@pytest.mark.parametrize("method", METHODS)
def test_a_comparable_second_stripe_is_ambiguous(method):
    settings = StripeSettings(method=method)
    first = render_stripe((40, 120), 40.3, 1.2, 150.0)
    for ratio, expected in ((0.8, REJECT_AMBIGUOUS), (0.3, REJECT_OK)):
        second = render_stripe((40, 120), 80.6, 1.2, ratio * 150.0, background_dn=0.0)
        laser = cv2.add(first.laser, second.laser)
        stripe = extract_stripe(laser, first.ambient, settings=settings)
        assert np.all(stripe.reason[6:-6] == expected), REJECT_NAMES[expected]
    np.testing.assert_allclose(stripe.centre[6:-6], 40.3, atol=0.05)


@pytest.mark.parametrize("method", METHODS)
def test_a_shoulder_is_part_of_the_stripe_and_a_dip_makes_a_second(method):
    """A real stripe 12 px wide with a shoulder at 60 % of its peak 8 px from it: no dip
    between them, one stripe. The same bump 30 px away, with background between: two."""
    settings = StripeSettings(method=method)
    stripe = render_stripe((80, 120), 40.3, 5.0, 150.0)
    rows = slice(20, -20)  # clear of the first and last rows of Steger's widened kernel
    for gap, expected in ((8.0, REJECT_OK), (30.0, REJECT_AMBIGUOUS)):
        bump = render_stripe((80, 120), 40.3 + gap, 2.0, 90.0, background_dn=0.0)
        laser = cv2.add(stripe.laser, bump.laser)
        found = extract_stripe(laser, stripe.ambient, settings=settings)
        assert np.all(found.reason[rows] == expected), REJECT_NAMES[found.reason[40]]


def test_a_stripe_along_the_scan_line_is_not_guessed():
    """A horizontal stripe searched row by row: its rows are one plateau as long as the row."""
    frame = render_stripe((240, 48), 24.3, 1.5, 150.0, snr=40.0, seed=4)
    laser, ambient = frame.laser.T.copy(), frame.ambient.T.copy()
    stripe = extract_stripe(laser, ambient, orientation="vertical")
    lit = laser.astype(int).max(axis=1) - ambient.max(axis=1) > 50
    assert lit.sum() >= 3
    assert np.all(stripe.reason[lit] == REJECT_TOO_WIDE)
    assert not stripe.valid.any()


@pytest.mark.parametrize(("method", "margin"), [("gaussian", 2), ("com", 7), ("steger", 6)])
def test_a_peak_whose_support_leaves_the_image_is_a_bad_fit(method, margin):
    """Within ``margin`` px of the edge the stripe does not fall to half its peak inside the
    image (a sigma 1 px stripe), or the com window or Steger's kernel leaves it."""
    settings = StripeSettings(method=method)
    for column, fits in ((margin - 1.0, False), (margin + 0.2, True)):
        frame = render_stripe((30, 40), column, 1.0, 150.0)
        stripe = extract_stripe(frame.laser, frame.ambient, settings=settings)
        rows = slice(6, -6)  # clear of Steger's first and last rows
        assert np.all(stripe.valid[rows] == fits)
        assert fits or np.all(stripe.reason[rows] == REJECT_BAD_FIT)


# --- noise estimate ---------------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [0.5, 1.0, 2.0, 5.0])
def test_noise_sigma_of_a_saturated_difference(sigma):
    rng = np.random.default_rng(11)
    signed = np.rint(rng.normal(0.0, sigma, (480, 640)))
    signed[:, 300:330] += 200  # a wide stripe: 5 % of the pixels
    laser_minus_ambient = np.clip(signed, 0, 255).astype(np.uint8)
    ambient_minus_laser = np.clip(-signed, 0, 255).astype(np.uint8)
    # the reversed difference, as the extractor reads it, has no stripe in it
    assert noise_sigma(ambient_minus_laser) == pytest.approx(sigma, rel=0.1)
    assert noise_sigma(laser_minus_ambient) == pytest.approx(sigma, rel=0.2)


def test_noise_sigma_edge_cases():
    assert noise_sigma(np.zeros((100, 100), np.uint8)) == 0.0
    assert noise_sigma(np.full((100, 100), 255, np.uint8)) == np.inf
    with pytest.raises(ValueError, match="uint8"):
        noise_sigma(np.zeros((10, 10)))


# --- the Stripe and the arguments -------------------------------------------------------------


def test_stripe_fields_and_coordinates():
    frame = render_stripe((30, 50), 20.4, 1.2, 120.0, slope=0.1)
    vertical = extract_stripe(frame.laser, frame.ambient)
    assert vertical.orientation == "vertical"
    assert vertical.line.dtype.kind == "i" and np.array_equal(vertical.line, np.arange(30))
    assert vertical.centre.dtype == np.float64 and vertical.reason.dtype == np.uint8
    assert vertical.valid.dtype == bool and np.all(vertical.reason[vertical.valid] == REJECT_OK)
    u, v = vertical.pixels().T
    np.testing.assert_allclose(u, frame.truth[vertical.lines()], atol=0.05)
    np.testing.assert_array_equal(v, vertical.lines())

    horizontal = extract_stripe(frame.laser.T, frame.ambient.T, orientation="horizontal")
    assert len(horizontal.line) == 30
    u, v = horizontal.pixels().T
    np.testing.assert_array_equal(u, horizontal.lines())
    np.testing.assert_allclose(v, frame.truth[horizontal.lines()], atol=0.05)


def test_without_ambient_the_laser_frame_is_the_difference():
    frame = render_stripe((30, 50), 20.4, 1.2, 120.0, background_dn=0.0, snr=40.0)
    given_none = extract_stripe(frame.laser, None)
    given_zero = extract_stripe(frame.laser, np.zeros_like(frame.laser))
    assert np.array_equal(given_none.centre, given_zero.centre, equal_nan=True)


def test_bad_arguments_are_refused():
    laser = np.zeros((10, 20), np.uint8)
    with pytest.raises(ValueError, match="uint8"):
        extract_stripe(laser.astype(np.uint16), None)
    with pytest.raises(ValueError, match="ambient"):
        extract_stripe(laser, np.zeros((10, 21), np.uint8))
    with pytest.raises(ValueError, match="orientation"):
        extract_stripe(laser, None, orientation="diagonal")
    with pytest.raises(ValueError, match="method"):
        StripeSettings(method="parabola")
    with pytest.raises(ValueError, match="window_px"):
        StripeSettings(window_px=0)


# --- the simulator's truth --------------------------------------------------------------------


@pytest.fixture(scope="module")
def fig10_frames():
    return fixture_frames(SessionReader(SESSIONS / "fig10"))


@pytest.mark.parametrize(
    ("method", "rms", "valid"),
    [("gaussian", 0.055, 0.99), ("steger", 0.075, 0.98), ("com", 0.08, 0.99)],
)
def test_centres_agree_with_the_simulators_truth(fig10_frames, method, rms, valid):
    """Measured: RMS 0.051 (gaussian), 0.066 (steger), 0.073 (com) px, valid on 99.5 % of the
    clean rows (98.4 % for Steger, whose kernel leaves out rows at the image's ends); 2 %
    outliers, most on rows where the image shows a stripe that has no true centre."""
    scores = fixture_scores(fig10_frames, StripeSettings(method=method))
    assert scores["rms"] < rms
    assert abs(scores["bias"]) < 0.005
    assert scores["valid_fraction"] > valid
    assert scores["outlier_fraction"] < 0.025


# --- real FabScanPi frames --------------------------------------------------------------------


@pytest.fixture(scope="module")
def fabscan():
    return fabscan_frames()


@needs_fabscan
def test_a_stripe_is_found_on_every_fabscan_laser_frame(fabscan):
    settings = StripeSettings()
    for number, image, rows in fabscan:
        stripe = extract_stripe(image, None, settings=settings)
        if number == FABSCAN_OFF_BOARD:
            v = stripe.pixels()[:, 1]
            assert stripe.valid.any() and not np.any((v >= rows[0]) & (v <= rows[1]))
        else:
            assert stripe.valid.mean() > 0.75, number  # measured 0.82 at least, 0.94 median


@needs_fabscan
@pytest.mark.parametrize(
    ("method", "median_rms"), [("gaussian", 0.45), ("steger", 0.45), ("com", 0.6)]
)
def test_fabscan_centres_on_the_board_lie_on_a_smooth_curve(fabscan, method, median_rms):
    """Per laser frame, the residual to a cubic u(v) over the board's rows; measured median
    0.36 (gaussian), 0.35 (steger), 0.48 (com) px, worst 1.8-2.0 px. Speckle on stripes 7-25 px
    wide sets the floor; where the stripe runs along a
    boundary between square columns, black and white alternate under it and pull its
    intensity centre from side to side by up to 3 px, which no intensity-based centre avoids
    (the worst frames)."""
    settings = StripeSettings(method=method)
    rms, kept = [], []
    for number, image, rows in fabscan:
        if number != FABSCAN_OFF_BOARD:
            r, k = curve_residual(extract_stripe(image, None, settings=settings), rows)
            rms.append(r)
            kept.append(k)
    assert np.median(rms) < median_rms
    assert max(rms) < 2.3
    assert np.median(kept) > 0.95
