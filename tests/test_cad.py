"""CAD subtraction: distances to a plate, mesh files, and the Fig. 10 fixture's true voxels."""

from __future__ import annotations

import csv

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from stripescan.config.replay_config import CadSettings
from stripescan.config.scene import load_scene
from stripescan.modeling.cad import DEFAULT_THRESHOLD_VOXELS, CadModel, subtract_cad
from stripescan.modeling.shapes import Shape
from tests.conftest import SESSIONS

FIG10 = SESSIONS / "fig10" / "truth"
# A voxel holding a piece of surface has its centre within half its diagonal of that surface.
HALF_DIAGONAL_MM = 0.5 * np.sqrt(3) * 10.0


def _plate(role: str = "cad") -> Shape:
    """A 200 × 100 × 10 mm plate centred on (100, 50, 5): its top face at z = 10 mm."""
    T = np.eye(4)
    T[:3, 3] = (100.0, 50.0, 5.0)
    return Shape(
        name="plate", kind="plate", size_mm=(200.0, 100.0, 10.0), T_world_shape=T, role=role
    )


# Points at known distances from the plate (world mm): above the top face, below the bottom
# one, beyond an edge, beyond a corner, and on the surface.
POINTS = np.array(
    [
        [100.0, 50.0, 30.0],
        [20.0, 80.0, -7.0],
        [230.0, 50.0, 5.0],
        [-3.0, -4.0, 5.0],
        [100.0, 50.0, 10.0],
    ]
)
DISTANCES = np.array([20.0, 7.0, 30.0, 5.0, 0.0])


def test_distance_to_a_plate_matches_geometry() -> None:
    cad = CadModel.from_shapes([_plate()])
    np.testing.assert_allclose(cad.distance(POINTS), DISTANCES, atol=1e-3)


def test_subtract_cad_keeps_points_strictly_beyond_the_threshold() -> None:
    cad = CadModel.from_shapes([_plate()])
    split = subtract_cad(POINTS, cad, threshold_mm=7.5)
    np.testing.assert_array_equal(split.obstacle, [True, False, True, False, False])
    assert (split.kept, split.removed, split.threshold_mm) == (2, 3, 7.5)


def test_from_shapes_ignores_obstacles_and_needs_some_cad() -> None:
    far = np.eye(4)
    far[:3, 3] = (1000.0, 0.0, 0.0)
    cube = Shape(name="cube", kind="box", size_mm=(50, 50, 50), T_world_shape=far, role="obstacle")
    cad = CadModel.from_shapes([_plate(), cube])
    assert cad.mesh_count == 1
    # A point on the obstacle's face is far from the CAD: the obstacle is not part of it.
    assert cad.distance(np.array([[975.0, 0.0, 0.0]]))[0] == pytest.approx(775.0, abs=1e-3)
    with pytest.raises(ValueError, match="role 'cad'"):
        CadModel.from_shapes([cube])


@pytest.mark.parametrize("suffix", [".stl", ".ply"])
def test_mesh_files_give_the_same_distances(tmp_path, suffix: str) -> None:
    path = tmp_path / f"plate{suffix}"
    assert o3d.io.write_triangle_mesh(str(path), _plate().world_mesh())
    cad = CadModel.from_mesh_files([path])
    np.testing.assert_allclose(cad.distance(POINTS), DISTANCES, atol=1e-3)


def test_bad_input_is_refused(tmp_path) -> None:
    cad = CadModel.from_shapes([_plate()])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        cad.distance(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="threshold_mm"):
        subtract_cad(POINTS, cad, threshold_mm=-1.0)
    with pytest.raises(FileNotFoundError):
        CadModel.from_mesh_files([tmp_path / "missing.stl"])
    assert cad.distance(np.zeros((0, 3))).shape == (0,)


def _fig10_truth() -> tuple[np.ndarray, np.ndarray]:
    """The Fig. 10 fixture's true voxel centres (world mm) and their obstacle mask."""
    with open(FIG10 / "voxels.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    centres = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    return centres, np.array([r["role"] == "obstacle" for r in rows])


def test_fig10_cad_subtraction_keeps_obstacles_and_removes_cad() -> None:
    scene = load_scene(FIG10 / "scene.yaml")
    centres, truth = _fig10_truth()
    cad = CadModel.from_shapes(scene.all_shapes())
    threshold = DEFAULT_THRESHOLD_VOXELS * scene.workspace.voxel_mm
    assert threshold == 15.0
    split = subtract_cad(centres, cad, threshold_mm=threshold)

    # Every CAD voxel lies within half a voxel diagonal of its surface, so none survives.
    assert cad.distance(centres[~truth]).max() <= HALF_DIAGONAL_MM
    true_positive = np.count_nonzero(split.obstacle & truth)
    assert true_positive == split.kept  # precision 1
    # Obstacle voxels are lost only where an obstacle meets the CAD (the floor, the base plate
    # and the rib plate that runs into both obstacles): measured 39 of 2640, recall 0.985.
    assert true_positive / np.count_nonzero(truth) >= 0.98

    obstacles = [shape for shape in scene.shapes if shape.role == "obstacle"]
    o3d.utility.random.seed(1)  # the surface samples, and so the test, repeat exactly
    samples = np.vstack(
        [np.asarray(s.world_mesh().sample_points_uniformly(50_000).points) for s in obstacles]
    )
    contact = samples[cad.distance(samples) < 1.0]
    lost = centres[truth & ~split.obstacle]
    assert len(lost) > 0
    # Each lost voxel holds obstacle surface within 15 mm of the CAD, so lies within the
    # threshold plus half a voxel diagonal of where an obstacle touches the CAD.
    gap, _ = cKDTree(contact).query(lost)
    assert gap.max() <= threshold + HALF_DIAGONAL_MM


def test_a_threshold_told_of_the_registration_error_takes_a_misplaced_cads_voxels() -> None:
    """The Fig. 10 voxels 15 mm above the CAD: at the default threshold 98 of the CAD's own
    voxels (the floor's) come out as obstacles; told to expect 15 mm, none does, and 98.4 % of
    the obstacle voxels stay (measured)."""
    scene = load_scene(FIG10 / "scene.yaml")
    centres, truth = _fig10_truth()
    cad = CadModel.from_shapes(scene.all_shapes())
    moved = centres + [0.0, 0.0, 15.0]
    plain = subtract_cad(moved, cad, threshold_mm=CadSettings().threshold_mm(10.0))
    told = CadSettings(registration_error_mm=15.0)
    assert told.threshold_mm(10.0) == 30.0
    expecting = subtract_cad(moved, cad, threshold_mm=told.threshold_mm(10.0))
    assert np.count_nonzero(plain.obstacle & ~truth) > 50
    assert np.count_nonzero(expecting.obstacle & ~truth) == 0
    assert np.count_nonzero(expecting.obstacle & truth) / np.count_nonzero(truth) >= 0.98
    with pytest.raises(ValueError, match="registration_error_mm must be a non-negative"):
        CadSettings(registration_error_mm=-1.0)
