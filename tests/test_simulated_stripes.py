"""Stripe extraction on what real stripes do, simulated with their truth: widths from 2 to 15 px,
clipped cores, laser speckle, blooming, a reflection in the cover glass, a background wall and
colour frames. Each scene is the Fig. 10 scene's short scan with one effect; the default method
is scored against the true centres (RMS and bias over rows with one true centre, the share of
them measured)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.simulator.imaging import Imaging
from stripescan.simulator.record import simulate
from stripescan.simulator.simulated_rig import DEFAULT_LASERS
from stripescan.triangulation.stripes import StripeSettings, extract_stripe
from stripescan.utils.validation import FieldError
from tests.conftest import SCENES
from tests.helpers.simulated import short_scene
from tests.helpers.stripe_scores import session_scores

QUIET = {"ambient_dn": 16, "full_well_e": 16000, "read_noise_dn": 0.3}  # the fixture's sensor
WALL = {
    "name": "wall", "kind": "plate", "size_mm": [1000, 10, 800], "role": "cad", "albedo": 0.6,
    "pose": {"position_mm": [500, 700, 400]},
}  # fmt: skip


def lasers(**change) -> dict:
    return {"lasers": [dict(laser, **change) for laser in DEFAULT_LASERS]}


def recorded(folder: Path, **overrides) -> SessionReader:
    simulate(load_scene(short_scene(folder, sweeps=2, **overrides)), folder / "session")
    return SessionReader(folder / "session")


# (overrides of the scene, least and most median width px, most RMS px, least share measured)
# with what was measured: RMS, share measured, median width.
CASES = {
    # 0.068 px, 1.00, 2.0 px
    "2 px wide": ({"rig": lasers(sheet_sigma_mm=0.7)}, 1.8, 2.5, 0.1, 0.99),
    # 0.121 px, 0.99, 15.5 px: a wide stripe smears over corners and edges
    "15 px wide": ({"rig": lasers(sheet_sigma_mm=8.5)}, 13.0, 18.0, 0.15, 0.98),
    # 0.068 px, 1.00, 5.8 px; 99 % of the lines have clipped cores
    "clipped": ({"rig": lasers(peak_dn=3000.0)}, 4.5, 7.0, 0.09, 0.99),
    # 0.254 px, 1.00: speckle of contrast 0.5 moves the intensity's centre
    "speckle": (
        {"imaging": QUIET | {"speckle_contrast": 0.5, "speckle_grain_px": 2.0}},
        2.5, 4.5, 0.32, 0.99,
    ),
    # 0.043 px, 1.00
    "bloom": ({"imaging": QUIET | {"bloom_fraction": 0.2, "bloom_sigma_px": 12.0}}, 2.5, 4.5,
              0.06, 0.99),
    # 0.040 px, 1.00: a ghost at 30 % of the stripe, 14 px aside, is below the ambiguity ratio
    "reflection": (
        {"imaging": QUIET | {"reflection_fraction": 0.3, "reflection_offset_px": [14, 3]}},
        2.5, 4.5, 0.06, 0.99,
    ),
    # 0.043 px, 1.00: the stripe on a wall behind the scene is a stripe of its own
    "background wall": ({"shapes": "add wall"}, 2.5, 4.5, 0.06, 0.99),
    # 0.042 px, 1.00: a red laser read from the red channel of colour frames
    "colour": ({"imaging": QUIET | {"laser_rgb": [1.0, 0.1, 0.05]}}, 2.5, 4.5, 0.06, 0.99),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES))
def test_the_default_method_on_a_real_stripes_effect(tmp_path, case):
    overrides, narrowest, widest, rms, measured = CASES[case]
    if overrides.get("shapes") == "add wall":
        shapes = yaml.safe_load((SCENES / "fig10.yaml").read_text())["shapes"]
        overrides = {"shapes": [*shapes, WALL]}
    scores = session_scores(recorded(tmp_path, **overrides), StripeSettings())
    assert narrowest <= scores["median_width_px"] <= widest, scores
    assert scores["rms"] < rms and abs(scores["bias"]) < 0.02, scores
    assert scores["valid_fraction"] > measured, scores
    if case == "clipped":
        assert scores["clipped_fraction"] > 0.9, scores


def test_a_bright_reflection_makes_the_lines_ambiguous_not_wrong(tmp_path):
    """A ghost at 70 % of the stripe is a second stripe: the lines are rejected."""
    imaging = QUIET | {"reflection_fraction": 0.7, "reflection_offset_px": [14, 3]}
    scores = session_scores(recorded(tmp_path, imaging=imaging), StripeSettings())
    assert scores["valid_fraction"] < 0.1, scores  # measured 0.02


def test_colour_frames_hold_the_lasers_light_in_its_channel(tmp_path):
    reader = recorded(tmp_path, imaging=QUIET | {"laser_rgb": [1.0, 0.1, 0.05]})
    assert reader.cameras[0].pixel_format == "BGR3" and reader.info["format_version"] == 2
    rig = load_rig_calibration(reader.calibration_dir / "rig.yaml")
    assert {laser.intensity.name for laser in rig.lasers} == {"red"}
    frames = reader.sweeps()[0]
    laser = reader.read_image(next(f for f in frames if f.laser == 1 and f.camera == "cam0"))
    ambient = reader.read_image(next(f for f in frames if f.laser == -1 and f.camera == "cam0"))
    stripe = (laser.astype(int) - ambient).max(axis=(0, 1))  # B, G, R
    assert stripe[2] > 100 and stripe[0] < 0.2 * stripe[2]
    red = extract_stripe(laser, ambient, intensity=rig.lasers[1].intensity)
    grey = extract_stripe(laser, ambient)
    assert np.nanmedian(grey.peak[grey.valid]) < 0.5 * np.nanmedian(red.peak[red.valid])


def test_speckle_is_multiplicative_and_new_in_every_frame():
    """With no other noise: the laser's light keeps its mean and gets the contrast asked for,
    a new pattern each frame; the ambient light is not speckled."""
    imaging = Imaging(
        speckle_contrast=0.8, speckle_grain_px=2.0, read_noise_dn=0.0, full_well_e=1e12,
        blur_sigma_px=0.0,
    )  # fmt: skip
    rng = np.random.default_rng(1)
    dark, lit = np.zeros((200, 200)), np.full((200, 200), 40.0)
    frames = [imaging.expose(dark, lit, rng).astype(float) for _ in range(2)]
    for frame in frames:
        assert frame.mean() == pytest.approx(40.0, rel=0.03)
        assert frame.std() / frame.mean() == pytest.approx(0.8, rel=0.1)
    assert np.mean(frames[0] != frames[1]) > 0.9
    assert np.all(imaging.expose(lit, None, rng) == 40)
    assert np.all(imaging.expose(lit, dark, rng) == 40)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"speckle_contrast": 1.5}, "speckle_contrast"),
        ({"bloom_sigma_px": 0}, "bloom_sigma_px"),
        ({"reflection_fraction": 1.0}, "reflection_fraction"),
        ({"reflection_offset_px": (1.0,)}, "reflection_offset_px"),
        ({"laser_rgb": (0.0, 0.0, 0.0)}, "laser_rgb"),
    ],
)
def test_bad_effects_are_refused(change, field):
    with pytest.raises(FieldError, match=field):
        Imaging(**change)
