"""How a laser's stripe shows in the images: intensities of colour frames, image regions, their
rig.yaml form, the region proposed from a working volume, and their use in stripe extraction."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.laser_imaging import (
    HalfPlaneRegion,
    Intensity,
    PolygonRegion,
    propose_region,
)
from stripescan.calibration.planes import Plane
from stripescan.calibration.rig_calibration import (
    LaserPlane,
    RigCalibration,
    load_rig_calibration,
    save_rig_calibration,
)
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import (
    REJECT_BAD_FIT,
    REJECT_OUTSIDE,
    StripeSettings,
    extract_stripe,
)
from stripescan.utils.validation import FieldError
from tests.helpers.synthetic_stripes import render_stripe

# --- intensity ---------------------------------------------------------------------------------


def test_a_channel_is_read_as_it_is_and_clips_there():
    image = np.zeros((4, 5, 3), np.uint8)
    image[..., 2] = 200
    image[..., 1] = 255  # a white-light channel the red laser's intensity ignores
    intensity, clip = Intensity((0.0, 0.0, 1.0)).of(image)
    assert intensity.dtype == np.uint8 and np.all(intensity == 200) and np.all(clip == 200)
    assert Intensity((0.0, 0.0, 1.0)).name == "red"


def test_weights_sum_the_channels_and_clip_on_the_highest_weighed():
    image = np.zeros((2, 3, 3), np.uint8)
    image[..., 0], image[..., 1], image[..., 2] = 40, 100, 255
    intensity, clip = Intensity((0.0, -0.5, 1.0)).of(image)
    assert np.all(intensity == 205) and np.all(clip == 255)
    grey, _ = Intensity().of(image)
    expected = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    assert np.abs(grey.astype(int) - expected).max() <= 1
    assert Intensity().name == "grey" and Intensity((0.0, -0.5, 1.0)).name is None


def test_a_grey_frame_is_its_own_intensity():
    image = np.arange(12, dtype=np.uint8).reshape(3, 4)
    intensity, clip = Intensity((0.0, 1.0, 0.0)).of(image)
    assert intensity is image and clip is image


def test_bad_intensities_are_refused():
    with pytest.raises(FieldError, match="positive weight"):
        Intensity((0.0, -1.0, 0.0))
    with pytest.raises(FieldError, match="3 finite"):
        Intensity((1.0, 0.0))
    with pytest.raises(ValueError, match="uint8"):
        Intensity().of(np.zeros((3, 4, 2), np.uint8))


# --- regions -----------------------------------------------------------------------------------


def test_a_polygon_holds_the_pixel_centres_inside_it():
    mask = PolygonRegion([[1.5, 0.5], [5.5, 0.5], [5.5, 3.5], [1.5, 3.5]]).mask(6, 8)
    expected = np.zeros((6, 8), bool)
    expected[1:4, 2:6] = True  # centres 2..5 across, 1..3 down lie strictly inside
    assert mask.shape == (6, 8) and mask[expected].all()
    assert not mask[:, :1].any() and not mask[5:, :].any() and not mask[:, 7:].any()


def test_a_half_plane_keeps_the_side_of_its_point():
    region = HalfPlaneRegion([[3.0, 0.0], [3.0, 10.0]], [10.0, 5.0])
    mask = region.mask(4, 8)
    assert mask[:, 3:].all() and not mask[:, :3].any()  # the line itself is kept
    with pytest.raises(FieldError, match="off the line"):
        HalfPlaneRegion([[3.0, 0.0], [3.0, 10.0]], [3.0, 5.0])
    with pytest.raises(FieldError, match="distinct"):
        HalfPlaneRegion([[3.0, 1.0], [3.0, 1.0]], [0.0, 0.0])


def test_no_centre_is_taken_outside_the_region():
    """A second, brighter stripe outside the laser's region neither wins nor makes its lines
    ambiguous; lines the region does not reach are counted as outside."""
    first = render_stripe((60, 160), 40.3, 1.2, 100.0)
    second = render_stripe((60, 160), 120.6, 1.2, 200.0, background_dn=0.0)
    laser = cv2.add(first.laser, second.laser)
    region = PolygonRegion([[10, 5], [90, 5], [90, 50], [10, 50]]).mask(60, 160)
    stripe = extract_stripe(laser, first.ambient, region=region)
    inside = slice(6, 50)
    assert stripe.valid[inside].all()
    np.testing.assert_allclose(stripe.centre[inside], first.truth[inside], atol=0.05)
    assert np.all(stripe.reason[:5] == REJECT_OUTSIDE) and np.all(
        stripe.reason[51:] == REJECT_OUTSIDE
    )


def test_a_stripe_cut_by_the_region_edge_is_a_bad_fit():
    frame = render_stripe((30, 100), 40.3, 2.0, 150.0)
    region = np.zeros((30, 100), bool)
    region[:, 41:] = True  # the edge runs through the stripe's core
    stripe = extract_stripe(frame.laser, frame.ambient, region=region)
    assert np.all(stripe.reason == REJECT_BAD_FIT)


def test_a_red_stripe_in_white_light_is_read_from_its_channel():
    """A red stripe over a bright white background: the red channel holds only the stripe
    above the ambient, which the subtraction removes; grey would hold it too, weaker."""
    frame = render_stripe((40, 80), 30.4, 1.5, 120.0, background_dn=90.0, snr=60.0, seed=2)
    laser = np.dstack([frame.ambient, frame.ambient, frame.laser])
    ambient = np.dstack([frame.ambient] * 3)
    red = extract_stripe(laser, ambient, intensity=Intensity((0.0, 0.0, 1.0)))
    assert red.valid[3:-3].all()
    np.testing.assert_allclose(red.centre[3:-3], frame.truth[3:-3], atol=0.1)
    grey = extract_stripe(laser, ambient)
    assert np.nanmedian(grey.peak) < 0.4 * np.nanmedian(red.peak)


# --- in rig.yaml -------------------------------------------------------------------------------


def _rig(**laser) -> RigCalibration:
    camera = CameraModel.from_fov("cam0", 160, 60, 60.0)
    return RigCalibration(
        "colour-rig", (camera,), (np.eye(4),), (LaserPlane(0, [1.0, 0.0, 0.0], 0.0, **laser),),
        np.eye(4),
    )  # fmt: skip


def test_intensity_and_regions_round_trip_through_rig_yaml(tmp_path):
    regions = {"cam0": PolygonRegion([[10.0, 5.0], [90.5, 5.0], [50.0, 50.25]])}
    rig = _rig(intensity=Intensity((0.0, -0.25, 1.0)), regions=regions)
    save_rig_calibration(rig, tmp_path / "rig.yaml")
    document = yaml.safe_load((tmp_path / "rig.yaml").read_text())
    assert document["format_version"] == 2
    assert document["lasers"][0]["intensity"] == {"green": -0.25, "red": 1.0}
    loaded = load_rig_calibration(tmp_path / "rig.yaml").lasers[0]
    assert loaded.intensity == rig.lasers[0].intensity
    np.testing.assert_array_equal(loaded.regions["cam0"].vertices_px, regions["cam0"].vertices_px)
    # a named intensity and a half-plane, written by hand
    document["lasers"][0]["intensity"] = "green"
    document["lasers"][0]["regions"] = {
        "cam0": {"half_plane": {"through": [[80, 0], [80, 60]], "keep": [0, 0]}}
    }
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(document))
    loaded = load_rig_calibration(tmp_path / "rig.yaml").lasers[0]
    assert loaded.intensity.name == "green"
    mask = RigStripes(load_rig_calibration(tmp_path / "rig.yaml"), StripeSettings()).region(
        "cam0", 0, (60, 160)
    )
    assert mask[:, :81].all() and not mask[:, 81:].any()


def test_a_rig_without_them_stays_version_1(tmp_path):
    save_rig_calibration(_rig(), tmp_path / "rig.yaml")
    document = yaml.safe_load((tmp_path / "rig.yaml").read_text())
    assert document["format_version"] == 1 and set(document["lasers"][0]) == {
        "id",
        "normal",
        "offset_mm",
    }


@pytest.mark.parametrize(
    ("edit", "field", "expected"),
    [
        ({"intensity": "purple"}, "lasers[0].intensity", "one of grey, red, green, blue"),
        ({"intensity": {"infrared": 1}}, "lasers[0].intensity", "blue, green, red"),
        ({"intensity": {"green": -1}}, "lasers[0].intensity", "positive weight"),
        ({"regions": {"cam9": {"polygon": [[0, 0], [1, 0], [1, 1]]}}}, "regions", "a camera"),
        ({"regions": {"cam0": {"polygon": [[0, 0], [1, 0]]}}}, "polygon", "3 or more vertices"),
        ({"regions": {"cam0": {"polygon": "all"}}}, "lasers[0].regions.cam0.polygon", "a list"),
        ({"regions": {"cam0": {"circle": 3}}}, "lasers[0].regions.cam0", "exactly one of"),
        (
            {"regions": {"cam0": {"half_plane": {"through": [[0, 0], [0, 9]], "keep": [0, 4]}}}},
            "keep",
            "off the line",
        ),
    ],
)
def test_bad_intensities_and_regions_name_the_field(tmp_path, edit, field, expected):
    save_rig_calibration(_rig(), tmp_path / "rig.yaml")
    document = yaml.safe_load((tmp_path / "rig.yaml").read_text())
    document["format_version"] = 2
    document["lasers"][0].update(edit)
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(document))
    with pytest.raises(FieldError) as raised:
        load_rig_calibration(tmp_path / "rig.yaml")
    message = str(raised.value)
    assert "rig.yaml" in message and field in message and expected in message, message


# --- proposed from the working volume ----------------------------------------------------------


def test_the_proposed_region_is_where_the_plane_meets_the_volume():
    """A camera looking along z at a laser plane x = 20 mm; the volume is 400-600 mm deep. The
    plane's points there project to u = cx + f·20/z, between cx + f/30 and cx + f/20."""
    camera = CameraModel.from_fov("cam0", 640, 480, 60.0)
    f, cx = camera.K[0, 0], camera.K[0, 2]
    region = propose_region(
        camera,
        Plane(np.array([1.0, 0.0, 0.0]), 20.0),
        lambda points: (points[:, 2] >= 400.0) & (points[:, 2] <= 600.0),
        margin_px=5.0,
    )
    u = region.vertices_px[:, 0]
    near, far = cx + f * 20 / 400, cx + f * 20 / 600
    assert far - 5 - 4 - 0.5 <= u.min() <= far - 5 and near + 5 <= u.max() <= near + 5 + 4 + 0.5
    assert (
        propose_region(
            camera, Plane(np.array([1.0, 0.0, 0.0]), 20.0), lambda p: p[:, 2] > 1e6, margin_px=5.0
        )
        is None
    )
