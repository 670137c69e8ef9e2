"""Primitives fitted to visible surfaces: a box's faces, a cylinder's side and cap, a plane."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stripescan.modeling.primitives import fit_primitive

RNG = np.random.default_rng(4)


def _box_seen_from_above(size, yaw_deg, centre, n=3000, noise_mm=1.0) -> np.ndarray:
    """The top and two side faces of a box turned by ``yaw_deg`` about z, with noise."""
    half = np.asarray(size, dtype=float) / 2
    faces = []
    for axis, sign in ((2, 1), (0, -1), (1, -1)):
        local = RNG.uniform(-half, half, (n // 3, 3))
        local[:, axis] = sign * half[axis]
        faces.append(local)
    local = np.vstack(faces) + RNG.normal(0.0, noise_mm, (n - n % 3, 3))
    return local @ Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix().T + centre


def _cylinder_seen_from_above(radius, height, axis, centre, n=3000, noise_mm=1.0):
    """Half a cylinder's side and its top cap, its axis along ``axis``, with noise."""
    angle = RNG.uniform(-np.pi, 0.0, n // 2)
    z = RNG.uniform(-height / 2, height / 2, n // 2)
    side = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), z])
    r = radius * np.sqrt(RNG.random(n // 2))
    t = RNG.uniform(0.0, 2 * np.pi, n // 2)
    cap = np.column_stack([r * np.cos(t), r * np.sin(t), np.full(n // 2, height / 2)])
    local = np.vstack([side, cap]) + RNG.normal(0.0, noise_mm, (n, 3))
    turn = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])[0].as_matrix()
    return local @ turn.T + centre


def test_a_box_gives_its_yaw_and_sides():
    points = _box_seen_from_above((350, 300, 200), 25.0, (680.0, 480.0, 115.0))
    box, residuals = fit_primitive(points)
    assert box.kind == "box" and residuals["box"] < min(residuals["cylinder"], residuals["plane"])
    assert box.yaw_deg == pytest.approx(25.0, abs=0.5)  # of the four, the one in [0, 90)
    assert sorted(box.size_mm) == pytest.approx([200, 300, 350], abs=5.0)
    assert box.centre_mm == pytest.approx([680.0, 480.0, 115.0], abs=5.0)
    assert box.residual_mm < 3.0  # 1 mm of noise on each coordinate: 1.7 mm off the faces


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_a_cylinder_gives_its_axis_and_radius(tilt_deg):
    axis = Rotation.from_euler("x", tilt_deg, degrees=True).apply([0.0, 0.0, 1.0])
    points = _cylinder_seen_from_above(75.0, 300.0, axis, (320.0, 420.0, 200.0))
    cylinder, _ = fit_primitive(points)
    assert cylinder.kind == "cylinder"
    angle = np.degrees(np.arccos(min(1.0, abs(cylinder.axes[2] @ axis))))
    assert angle < 1.0
    assert cylinder.radius_mm == pytest.approx(75.0, abs=1.0)
    assert cylinder.size_mm[2] == pytest.approx(300.0, abs=5.0)
    assert cylinder.axes[2, 2] > 0  # upward
    assert np.allclose(cylinder.axes @ cylinder.axes.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(cylinder.axes) == pytest.approx(1.0)


def test_a_plane_is_a_plane():
    xy = RNG.uniform(0.0, 400.0, (2000, 2))
    points = np.column_stack([xy, 0.2 * xy[:, 0] + RNG.normal(0.0, 0.5, 2000)])
    plane, residuals = fit_primitive(points)
    assert plane.kind == "plane" and plane.residual_mm < 1.0
    normal = np.array([-0.2, 0.0, 1.0]) / np.hypot(0.2, 1.0)
    assert abs(plane.axes[2] @ normal) == pytest.approx(1.0, abs=1e-3)
    assert plane.as_dict()["kind"] == "plane" and set(residuals) <= {"box", "cylinder", "plane"}


def test_too_few_points_are_refused():
    with pytest.raises(ValueError, match="N ≥ 24"):
        fit_primitive(np.zeros((10, 3)))
