"""Tests of calibration.camera_model: projection, distortion and its inverse, rays, validation."""

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stripescan.calibration.camera_model import DISTORTION_MODELS, CameraModel

W, H = 640, 480


@st.composite
def mild_cameras(draw) -> CameraModel:
    """Cameras whose distortion is invertible over the whole image, every model.

    With fx, fy >= 588 px every pixel is within normalised distorted radius 0.72 of the principal
    point, and over these coefficient ranges r * radial(r) rises to at least 0.81 before it
    folds back, so each pixel has exactly one undistorted preimage.
    """
    model = draw(st.sampled_from(sorted(DISTORTION_MODELS)))
    fx = draw(st.floats(600.0, 900.0))
    fy = fx * draw(st.floats(0.98, 1.02))
    cx = (W - 1) / 2 + draw(st.floats(-20.0, 20.0))
    cy = (H - 1) / 2 + draw(st.floats(-20.0, 20.0))
    ranges = [(-0.12, 0.2), (-0.03, 0.03), (-2e-3, 2e-3), (-2e-3, 2e-3), (-5e-3, 5e-3)]
    ranges += [(-0.02, 0.02)] * 3
    dist = [draw(st.floats(*r)) for r in ranges[: DISTORTION_MODELS[model]]]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraModel("cam0", W, H, K, dist, model)


def image_pixels(step: int = 8) -> np.ndarray:
    """A grid over the image plus its four outer corners (pixel edges at -0.5 and W-0.5)."""
    u, v = np.meshgrid(np.arange(0, W, step), np.arange(0, H, step))
    corners = [[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5]]
    return np.vstack([np.column_stack((u.ravel(), v.ravel())), corners]).astype(np.float64)


pixel_in_image = st.tuples(st.floats(-0.5, W - 0.5), st.floats(-0.5, H - 0.5))


@given(mild_cameras(), pixel_in_image)
def test_distort_undistort_round_trip_over_the_image(camera, pixel):
    pixels = np.vstack([image_pixels(), pixel])
    xy = camera.undistort(pixels)
    assert np.all(np.isfinite(xy))
    assert np.max(np.abs(camera.distort(xy) - pixels)) < 1e-6
    # And the other way round, from normalised coordinates.
    assert np.max(np.abs(camera.undistort(camera.distort(xy)) - xy)) < 1e-10


@given(mild_cameras(), st.integers(0, 2**32 - 1))
def test_project_agrees_with_opencv(camera, seed):
    rng = np.random.default_rng(seed)
    # Within and a little beyond the field of view, where the distortion model is meant to hold.
    z = rng.uniform(50.0, 1000.0, size=(200, 1))
    points = np.hstack([rng.uniform([-0.9, -0.7], [0.9, 0.7], size=(200, 2)) * z, z])
    if camera.distortion_model == "equidistant":
        expected, _ = cv2.fisheye.projectPoints(
            points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.dist
        )
    else:
        expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), camera.K, camera.dist)
    np.testing.assert_allclose(camera.project(points), expected.reshape(-1, 2), rtol=0, atol=1e-9)


@given(mild_cameras(), st.floats(10.0, 5000.0))
def test_rays_are_unit_and_reproject_to_their_pixel(camera, depth_mm):
    pixels = image_pixels(step=16)
    rays = camera.rays(pixels)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.all(rays[:, 2] > 0)
    np.testing.assert_allclose(camera.project(rays * depth_mm), pixels, rtol=0, atol=1e-6)


def test_project_pinhole_by_hand():
    K = np.array([[500.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
    camera = CameraModel("cam0", W, H, K, np.zeros(5))
    np.testing.assert_allclose(camera.project([[100.0, -50.0, 1000.0]]), [[370.0, 220.0]])


def test_points_behind_or_on_the_camera_plane_give_nan():
    camera = CameraModel.from_fov("cam0", W, H, 60.0)
    pixels = camera.project([[0.0, 0.0, 100.0], [10.0, 0.0, 0.0], [1.0, 2.0, -5.0]])
    assert np.all(np.isfinite(pixels[0]))
    assert np.all(np.isnan(pixels[1:]))


def test_undistort_gives_nan_where_distortion_has_no_inverse():
    # k1 = -1: the distorted radius r (1 - r^2) peaks at 0.385, so 0.5 has no preimage.
    camera = CameraModel.from_fov("cam0", W, H, 90.0, dist=[-1.0, 0.0, 0.0, 0.0, 0.0])
    fx, cx, cy = camera.K[0, 0], camera.K[0, 2], camera.K[1, 2]
    xy = camera.undistort([[cx + 0.2 * fx, cy], [cx + 0.5 * fx, cy]])
    assert np.all(np.isfinite(xy[0]))
    assert np.all(np.isnan(xy[1]))


@given(mild_cameras())
def test_undistort_agrees_with_opencv(camera):
    pixels = image_pixels(step=32).reshape(-1, 1, 2)
    undistort = cv2.fisheye.undistortPoints if camera.distortion_model == "equidistant" else (
        cv2.undistortPoints
    )  # fmt: skip
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    expected = undistort(pixels, camera.K, camera.dist, criteria=criteria).reshape(-1, 2)
    np.testing.assert_allclose(camera.undistort(pixels.reshape(-1, 2)), expected, atol=1e-9)


def test_a_fisheye_sees_no_further_than_90_degrees():
    # theta_d = theta (1 - 0.3 theta^2) peaks at theta = 1.05 rad (theta_d 0.70): past it, none.
    camera = CameraModel.from_fov(
        "f", W, H, 120.0, dist=[-0.3, 0.0, 0.0, 0.0], distortion_model="equidistant"
    )
    fx, cx, cy = camera.K[0, 0], camera.K[0, 2], camera.K[1, 2]
    xy = camera.undistort([[cx + 0.5 * fx, cy], [cx + 0.75 * fx, cy]])
    assert np.all(np.isfinite(xy[0]))
    assert np.all(np.isnan(xy[1]))
    np.testing.assert_allclose(camera.distort(xy[:1]), [[cx + 0.5 * fx, cy]], atol=1e-9)


def test_single_points_keep_their_shape():
    camera = CameraModel.from_fov("cam0", W, H, 60.0, dist=[0.1, -0.05, 0.001, 0.0, 0.0])
    pixel = camera.project([10.0, -20.0, 300.0])
    assert pixel.shape == (2,)
    assert camera.distort([0.1, 0.2]).shape == (2,)
    assert camera.undistort(pixel).shape == (2,)
    assert camera.rays(pixel).shape == (3,)
    np.testing.assert_allclose(camera.project(camera.rays(pixel)), pixel, atol=1e-9)
    with pytest.raises(ValueError, match="points_cam"):
        camera.project([[1.0, 2.0]])


def test_pixel_grid_is_row_major_pixel_centres():
    camera = CameraModel.from_fov("cam0", 5, 3, 60.0)
    grid = camera.pixel_grid()
    assert grid.shape == (15, 2)
    assert grid.dtype == np.float64
    v, u = 2, 3
    np.testing.assert_array_equal(grid[v * 5 + u], [u, v])
    np.testing.assert_array_equal(grid[[0, 4, 5, 14]], [[0, 0], [4, 0], [0, 1], [4, 2]])


@pytest.mark.parametrize("hfov", [30.0, 60.0, 120.0])
def test_from_fov_round_trips_through_fov_deg(hfov):
    camera = CameraModel.from_fov("cam0", W, H, hfov)
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    assert fx == fy
    assert (cx, cy) == ((W - 1) / 2, (H - 1) / 2)
    horizontal, vertical = camera.fov_deg
    assert horizontal == pytest.approx(hfov, abs=1e-12)
    assert vertical == pytest.approx(math.degrees(2 * math.atan(H / (2 * fy))), abs=1e-12)
    assert camera.dist.shape == (5,) and not camera.dist.any()


def test_from_fov_rational_polynomial_has_eight_coefficients():
    camera = CameraModel.from_fov("cam0", W, H, 60.0, distortion_model="rational_polynomial")
    assert camera.dist.shape == (8,)


def test_arrays_are_read_only_copies():
    K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    dist = np.zeros((1, 5))  # the shape cv2.calibrateCamera returns
    camera = CameraModel("cam0", W, H, K, dist)
    K[0, 0] = 1.0
    assert camera.K[0, 0] == 500.0
    assert camera.dist.shape == (5,)
    with pytest.raises(ValueError):
        camera.K[0, 0] = 1.0
    with pytest.raises(ValueError):
        camera.dist[0] = 1.0


GOOD_K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0]]}, "K"),
        ({"K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 2.0]]}, "K"),
        ({"K": [[-500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]}, "K"),
        ({"K": [[500.0, 1.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]}, "K"),
        ({"K": [[np.nan, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]}, "K"),
        ({"distortion_model": "fisheye"}, "distortion_model"),
        ({"dist": np.zeros(8)}, "dist"),
        ({"dist": np.zeros(5), "distortion_model": "rational_polynomial"}, "dist"),
        ({"width": 0}, "width"),
        ({"height": 480.0}, "height"),
        ({"name": ""}, "name"),
    ],
)
def test_invalid_models_name_the_field(change, field):
    arguments = {"name": "cam0", "width": W, "height": H, "K": GOOD_K, "dist": np.zeros(5)}
    arguments.update(change)
    with pytest.raises(ValueError, match=rf"^{field}: expected"):
        CameraModel(**arguments)
