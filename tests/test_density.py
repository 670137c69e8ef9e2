"""The plane-fit density: zero on planes, high on a cube's edges and corners, floor, invariance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stripescan.modeling.density import mean_squared_plane_residual, plane_fit_density

SIDE_MM = 100.0
STEP_MM = 5.0


def _cube_grid() -> np.ndarray:
    """The surface of a 100 mm cube sampled on a 5 mm grid (mm), each point once."""
    g = np.arange(0.0, SIDE_MM + STEP_MM / 2, STEP_MM)
    a, b = (c.ravel() for c in np.meshgrid(g, g, indexing="ij"))
    faces = []
    for axis in range(3):
        u, v = (i for i in range(3) if i != axis)
        for level in (0.0, SIDE_MM):
            face = np.empty((len(a), 3))
            face[:, axis], face[:, u], face[:, v] = level, a, b
            faces.append(face)
    return np.unique(np.vstack(faces), axis=0)


def _on_faces(points: np.ndarray) -> np.ndarray:
    """How many of the cube's faces each point lies on: 1 face, 2 edge, 3 corner."""
    return np.count_nonzero((points == 0.0) | (points == SIDE_MM), axis=1)


def _face_centres(points: np.ndarray) -> np.ndarray:
    """Points on one face at least 3 grid steps from its edges."""
    # A point's distance to each pair of opposite faces; on a face the smallest is 0 and the
    # second smallest is its distance to the face's nearest edge.
    to_faces = np.sort(np.minimum(points, SIDE_MM - points), axis=1)
    return (_on_faces(points) == 1) & (to_faces[:, 1] >= 3 * STEP_MM)


def _random_cube_surface(n: int, seed: int) -> np.ndarray:
    """Points drawn uniformly on a 100 mm cube's surface (mm): no two distances tie."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, SIDE_MM, (n, 3))
    axis = rng.integers(0, 3, n)
    points[np.arange(n), axis] = rng.choice([0.0, SIDE_MM], n)
    return points


def test_points_on_a_plane_have_zero_raw_density() -> None:
    rng = np.random.default_rng(0)
    flat = np.c_[rng.uniform(0, 500, (400, 2)), np.zeros(400)]
    # Tilted and far from the origin: a plane in general position is as flat as z = 0.
    tilted = (flat + [800.0, -300.0, 1200.0]) @ Rotation.random(random_state=1).as_matrix().T
    for cloud in (flat, tilted):
        np.testing.assert_array_equal(mean_squared_plane_residual(cloud, 10), 0.0)
    np.testing.assert_allclose(plane_fit_density(tilted), 1 / 400)


def test_raw_density_is_the_mean_squared_residual_to_the_fitted_plane() -> None:
    rng = np.random.default_rng(6)
    cloud = rng.normal(0.0, [30.0, 20.0, 4.0], (12, 3)) + [100.0, 200.0, 300.0]
    # With every point its own neighbourhood's member, each point's neighbourhood is the cloud.
    centred = cloud - cloud.mean(axis=0)
    normal = np.linalg.svd(centred)[2][-1]
    expected = np.mean((centred @ normal) ** 2)
    np.testing.assert_allclose(mean_squared_plane_residual(cloud, 12), expected, rtol=1e-9)


def test_cube_edges_and_corners_outweigh_face_centres() -> None:
    cube = _cube_grid()
    raw = mean_squared_plane_residual(cube, 10)
    faces = _on_faces(cube)
    centres = _face_centres(cube)
    assert np.count_nonzero(centres) > 500
    np.testing.assert_array_equal(raw[centres], 0.0)
    # Measured: edges 2.79–3.9 mm², corners 3.75 mm² on a 5 mm grid.
    assert raw[faces == 2].min() > 2.5
    assert raw[faces == 3].min() > 3.5
    p = plane_fit_density(cube, floor=0.1)
    # With a floor of 0.1 × the mean, measured 49.6: edges and corners drawn ~50× as often.
    assert p[faces >= 2].mean() / p[centres].mean() > 40


def test_floor_sets_the_least_probability() -> None:
    cube = _cube_grid()
    n = len(cube)
    flat = _face_centres(cube)
    p0 = plane_fit_density(cube, floor=0.0)
    np.testing.assert_array_equal(p0[flat], 0.0)
    for floor in (0.5, 1.0, 4.0):
        p = plane_fit_density(cube, floor=floor)
        # The mean raw value adds floor × mean to each point: a flat point's share of the
        # total N × mean × (1 + floor) is floor / (N (1 + floor)), the least any point gets.
        assert p.min() == pytest.approx(floor / (n * (1 + floor)), rel=1e-12)
        np.testing.assert_allclose(p[flat], p.min())
        assert p.sum() == pytest.approx(1.0, abs=1e-12)
    assert plane_fit_density(cube, floor=1.0).min() == pytest.approx(1 / (2 * n), rel=1e-12)


def test_densities_sum_to_one() -> None:
    cloud = _random_cube_surface(1500, seed=2)
    for floor in (0.0, 0.3):
        p = plane_fit_density(cloud, neighbours=12, floor=floor)
        assert p.shape == (1500,)
        assert np.all(p >= 0)
        assert p.sum() == pytest.approx(1.0, abs=1e-12)


def test_rotation_and_translation_leave_the_density_unchanged() -> None:
    cloud = _random_cube_surface(2000, seed=3)
    R = Rotation.random(random_state=4).as_matrix()
    moved = cloud @ R.T + [350.0, -120.0, 900.0]
    raw = mean_squared_plane_residual(cloud, 10)
    assert raw.max() > 1.0  # the cloud has edges, so the comparison is not of zeros
    np.testing.assert_allclose(mean_squared_plane_residual(moved, 10), raw, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(
        plane_fit_density(moved, floor=0.2), plane_fit_density(cloud, floor=0.2), rtol=1e-6
    )


def test_bad_arguments_are_refused() -> None:
    cloud = _random_cube_surface(50, seed=5)
    with pytest.raises(ValueError, match="at least 3"):
        plane_fit_density(cloud, neighbours=2)
    with pytest.raises(ValueError, match="only 50 points"):
        plane_fit_density(cloud, neighbours=51)
    with pytest.raises(ValueError, match="floor"):
        plane_fit_density(cloud, floor=-0.1)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        plane_fit_density(cloud[:, :2])
    with pytest.raises(ValueError, match="finite"):
        plane_fit_density(np.vstack([cloud, [np.nan, 0, 0]]))
