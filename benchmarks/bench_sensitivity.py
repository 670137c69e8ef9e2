"""Sensitivity of the model to what a real cell gets wrong: robot pose noise, a hand–eye error
and a CAD registration offset, each at a few sizes, on the Fig. 10 fixture.

Each disturbance re-runs the chain on the same stripe frames: pose noise (a random translation
of each sweep's flange pose, normal with the given σ per axis, and a rotation of the given σ
about a random axis; seeded) and a hand–eye error (the sensor's calibrated mount moved along
its x or turned about it) before triangulation, a registration offset (the voxels moved
against the CAD, along world x, free space with them) before the CAD subtraction, once as it
is and once with the CAD threshold told to expect it (``cad.registration_error_mm``). The
figures are the strict point to mesh error (mm) and the coverage (%) at 50 and 250 nodes, and
the obstacles found, each beside the undisturbed figure as its baseline; how far each
disturbance moves them says which one a user must hold down.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks.figures import Figure
from stripescan.calibration.rig_calibration import RigCalibration
from stripescan.config.replay_config import ModelSettings, ReplayConfig
from stripescan.drivers.session import SessionReader
from stripescan.triangulation.free_space import FreeSpace
from stripescan.utils.transforms import matrix_to_pose, pose_to_matrix
from stripescan.workflows.obstacle_models import load_cad, model_voxels
from stripescan.workflows.session_triangulation import session_calibration, triangulate_session
from tests.conftest import SESSIONS

FIG10 = SESSIONS / "fig10"
NODES = (50, 250)
POSE_NOISE = ((1.0, 0.0), (2.0, 0.0), (5.0, 0.0), (0.0, 0.5), (0.0, 1.0))  # (mm, deg)
HAND_EYE = ((1.0, 0.0), (2.0, 0.0), (5.0, 0.0), (0.0, 0.5), (0.0, 1.0))
REGISTRATION_MM = (1.0, 2.0, 5.0, 10.0)


def run() -> list[Figure]:
    config = replace(ReplayConfig(), model=replace(ModelSettings(), nodes=NODES))
    cad = load_cad(FIG10 / "truth" / "scene.yaml")
    reader = SessionReader(FIG10)
    rig = session_calibration(reader)

    def figures(
        name: str,
        points: np.ndarray,
        free: FreeSpace,
        baseline: dict | None,
        expected_mm: float = 0.0,
    ) -> tuple[list, dict]:
        told = replace(config, cad=replace(config.cad, registration_error_mm=expected_mm))
        modelling = model_voxels(points, cad, told, voxel_mm=10.0, free_space=free)
        measured = _measure(modelling)
        out = [
            Figure(f"sensitivity_{name}_{key}", value, unit, None if baseline is None
                   else baseline[key], higher)
            for key, (value, unit, higher) in measured.items()
        ]  # fmt: skip
        return out, {key: value for key, (value, _, _) in measured.items()}

    clean = triangulate_session(reader, rig=rig)
    points, free = clean.grid.voxels().centroid_mm, clean.free_space()
    found, baseline = figures("none", points, free, None)
    for mm, deg in POSE_NOISE:
        noisy = triangulate_session(_with_pose_noise(reader, mm, deg, seed=0), rig=rig)
        name = f"pose_noise_{mm:g}mm_{deg:g}deg"
        found += figures(name, noisy.grid.voxels().centroid_mm, noisy.free_space(), baseline)[0]
    for mm, deg in HAND_EYE:
        moved = triangulate_session(reader, rig=_hand_eye_error(rig, mm, deg))
        name = f"hand_eye_{mm:g}mm_{deg:g}deg"
        found += figures(name, moved.grid.voxels().centroid_mm, moved.free_space(), baseline)[0]
    for mm in REGISTRATION_MM:
        # The whole measurement, free space included, offset from the CAD.
        offset = np.array([mm, 0.0, 0.0])
        lattice = replace(free.lattice, origin_mm=tuple(free.lattice.origin_mm + offset))
        shifted = replace(free, lattice=lattice)
        found += figures(f"registration_{mm:g}mm", points + offset, shifted, baseline)[0]
        # The same offset with the CAD threshold told to expect it.
        name = f"registration_{mm:g}mm_expected"
        found += figures(name, points + offset, shifted, baseline, expected_mm=mm)[0]
    return found


def _measure(modelling) -> dict[str, tuple[float, str, bool]]:
    """Per node count the strict error, the coverage and the obstacles found."""
    measured = {}
    for run in modelling.runs:
        error = run.model.error
        measured[f"{run.n_nodes}_point_to_mesh"] = (error.strict_mean_mm, "mm", False)
        measured[f"{run.n_nodes}_coverage"] = (100 * error.coverage, "%", True)
        measured[f"{run.n_nodes}_obstacles"] = (float(len(run.model.obstacles)), "", True)
    return measured


def _with_pose_noise(reader: SessionReader, mm: float, deg: float, seed: int) -> SessionReader:
    """``reader`` serving the same frames with each sweep's flange pose disturbed (the same
    disturbance for every frame of a sweep: the robot stood still through it)."""
    rng = np.random.default_rng(seed)
    disturbed = {}
    for sweep in reader.sweeps():
        turn = Rotation.from_rotvec(rng.normal(size=3) * np.radians(deg) / np.sqrt(3))
        disturbed[sweep] = (rng.normal(0.0, mm, 3), turn.as_matrix())
    noisy = copy.copy(reader)  # the session read once; only its frames' poses differ
    frames = []
    for frame in reader.frames:
        shift, turn = disturbed[frame.sweep]
        T = pose_to_matrix(np.asarray(frame.pose[:3]), np.asarray(frame.pose[3:]))
        T[:3, :3] = turn @ T[:3, :3]
        T[:3, 3] += shift
        position, quaternion = matrix_to_pose(T)
        frames.append(replace(frame, pose=(*map(float, position), *map(float, quaternion))))
    noisy.frames = frames
    return noisy


def _hand_eye_error(rig: RigCalibration, mm: float, deg: float) -> RigCalibration:
    """``rig`` with its sensor mount moved ``mm`` along the sensor's x and turned ``deg``
    about it."""
    error = np.eye(4)
    error[:3, :3] = Rotation.from_euler("x", deg, degrees=True).as_matrix()
    error[0, 3] = mm
    return replace(rig, T_flange_sensor=rig.T_flange_sensor @ error)
