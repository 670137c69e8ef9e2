"""Recording a scene with the simulated rig into a session, with the truth beside the images."""

from __future__ import annotations

import csv
import gzip
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from stripescan.calibration.rig_calibration import rig_calibration_writer
from stripescan.config.scene import Scene
from stripescan.drivers.session import CameraSpec, SessionWriter
from stripescan.drivers.session.session_format import ALL_LASERS, AMBIENT_LASER
from stripescan.simulator.imaging import read_imaging
from stripescan.simulator.render import Renderer
from stripescan.simulator.scan_path import scan_path
from stripescan.simulator.simulated_rig import read_sim_rig
from stripescan.simulator.stripe_truth import StripeTruth, stripe_truth
from stripescan.utils.transforms import matrix_to_pose

# Simulated clock: sweeps start SWEEP_PERIOD_NS apart, frames within one FRAME_PERIOD_NS apart.
SWEEP_PERIOD_NS = 200_000_000
FRAME_PERIOD_NS = 20_000_000
STRIPES_FILE = "stripes.csv.gz"
VOXELS_FILE = "voxels.csv"
SCENE_FILE = "scene.yaml"


@dataclass(frozen=True)
class SimulationSummary:
    """What a simulation wrote: counts, and the seconds spent rendering frames (ray casting,
    shading and exposure; not truth or writing)."""

    sweeps: int
    frames: int
    stripe_points: int
    voxels: int
    obstacle_voxels: int
    render_seconds: float


def frame_rng(seed: int, sweep: int, camera: int, laser_slot: int) -> np.random.Generator:
    """The noise generator of one frame: depends only on the seed and the frame's place, so a
    frame renders the same whatever else is rendered."""
    return np.random.default_rng([seed, sweep, camera, laser_slot])


def simulate(
    scene: Scene,
    out: Path,
    *,
    seed: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    together: bool = False,
    images: str = "png",
) -> SimulationSummary:
    """Render every sweep of the scene's path into a new session folder ``out``, its images
    stored as ``images`` ("png" or "netpbm").

    A sweep is one flange pose: an ambient frame with all lasers off, then one frame per laser
    or, ``together``, one frame with every laser on (laser -2), each grabbed by both cameras.
    The truth holds each laser's stripe apart, a together frame's too. ``seed`` overrides the
    scene's seed.
    """
    seed = scene.seed if seed is None else seed
    rig = read_sim_rig(scene.source, scene.rig)
    imaging = read_imaging(scene.source, scene.imaging)
    poses = scan_path(scene.source, scene.path, rig.T_flange_sensor)
    renderer = Renderer(scene, rig, imaging)
    pixel_format = "GREY" if imaging.laser_rgb is None else "BGR3"
    cameras = [
        CameraSpec(c.name, c.width, c.height, pixel_format, imaging.exposure_us)
        for c in rig.cameras
    ]
    laser_ids = [p.id for p in rig.lasers]
    truths: list[tuple[int, int, int, StripeTruth]] = []
    render_seconds = 0.0
    metadata = {"simulated": True, "scene": scene.name, "seed": seed}
    with SessionWriter(
        out,
        rig_name=rig.name,
        cameras=cameras,
        lasers=laser_ids,
        metadata=metadata,
        calibration=rig_calibration_writer(rig.calibration(imaging.laser_intensity())),
        lasers_together=together,
        images=images,
    ) as writer:
        for sweep, T_world_flange in enumerate(poses):
            position, quaternion = matrix_to_pose(T_world_flange)
            pose = (*position, *quaternion)
            lasers = renderer.lasers_in_world(T_world_flange)
            started = time.perf_counter()
            hits = [renderer.cast_camera(T_world_flange, k) for k in range(len(cameras))]
            render_seconds += time.perf_counter() - started
            ambient = [renderer.radiance(hits[k], k, None) for k in range(len(cameras))]
            steps = [(AMBIENT_LASER, None)]
            if together:
                steps.append((ALL_LASERS, lasers))
            else:
                steps += [(laser.projector.id, [laser]) for laser in lasers]
            for slot, (laser_id, lit) in enumerate(steps):
                for k, spec in enumerate(cameras):
                    started = time.perf_counter()
                    light = None if lit is None else renderer.radiance(hits[k], k, lit)
                    image = imaging.expose(ambient[k], light, frame_rng(seed, sweep, k, slot))
                    render_seconds += time.perf_counter() - started
                    record = writer.write_frame(
                        image,
                        sweep=sweep,
                        camera=spec.id,
                        laser=laser_id,
                        t_ns=sweep * SWEEP_PERIOD_NS + (slot * len(cameras) + k) * FRAME_PERIOD_NS,
                        exposure_us=imaging.exposure_us,
                        pose=pose,
                    )
                    for laser in lit or ():
                        truth = stripe_truth(renderer, T_world_flange, k, laser, hits[k])
                        truths.append((record.seq, k, laser.projector.id, truth))
            if progress is not None:
                progress(sweep + 1, len(poses))
        points, voxels, obstacle_voxels = _write_truth(writer.truth_dir, scene, cameras, truths)
    return SimulationSummary(
        len(poses),
        len(poses) * len(cameras) * (2 if together else len(laser_ids) + 1),
        points,
        voxels,
        obstacle_voxels,
        render_seconds,
    )


def _write_truth(
    folder: Path,
    scene: Scene,
    cameras: list[CameraSpec],
    truths: list[tuple[int, int, int, StripeTruth]],
) -> tuple[int, int, int]:
    """Write the true stripe centres and points, the observed voxels and the scene itself."""
    # Points are written to 0.1 µm and voxelised as written, so that the files agree exactly
    # even for points on a voxel face (the floor's top is one).
    all_points = np.round(np.vstack([t.points for *_, t in truths] + [np.zeros((0, 3))]), 4)
    all_shapes = np.concatenate([t.shape for *_, t in truths] + [np.zeros(0, np.int64)])
    with gzip.open(folder / STRIPES_FILE, "wt", newline="") as f:
        out = csv.writer(f)
        out.writerow(["seq", "camera", "laser", "row", "col", "x", "y", "z", "shape"])
        start = 0
        for seq, k, laser_id, truth in truths:
            for v, u, p, shape in zip(
                truth.rows,
                truth.cols,
                all_points[start : start + len(truth)],
                truth.shape,
                strict=True,
            ):
                out.writerow(
                    [
                        seq,
                        cameras[k].id,
                        laser_id,
                        v,
                        f"{u:.5f}",
                        f"{p[0]:.4f}",
                        f"{p[1]:.4f}",
                        f"{p[2]:.4f}",
                        shape,
                    ]
                )
            start += len(truth)
    lattice = scene.workspace.lattice
    ijk = lattice.index(all_points)
    inside = scene.workspace.contains(ijk)
    voxel_ids, first, hits = np.unique(ijk[inside], axis=0, return_index=True, return_counts=True)
    shapes = scene.all_shapes()
    voxel_shapes = all_shapes[inside][first]
    centres = lattice.centres(voxel_ids)
    with open(folder / VOXELS_FILE, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["i", "j", "k", "x", "y", "z", "hits", "shape", "role"])
        for (i, j, k), c, n, s in zip(voxel_ids, centres, hits, voxel_shapes, strict=True):
            out.writerow(
                [
                    i,
                    j,
                    k,
                    f"{c[0]:.1f}",
                    f"{c[1]:.1f}",
                    f"{c[2]:.1f}",
                    n,
                    shapes[s].name,
                    shapes[s].role,
                ]
            )
    _write_scene(folder, scene)
    obstacle = sum(shapes[s].role == "obstacle" for s in voxel_shapes)
    return len(all_points), len(voxel_ids), int(obstacle)


def _write_scene(folder: Path, scene: Scene) -> None:
    """The scene file as it was read, its mesh files copied beside it so it stands alone."""
    raw = dict(scene.raw)
    raw["shapes"] = [dict(s) for s in raw.get("shapes", [])]
    for item, shape in zip(raw["shapes"], scene.shapes, strict=True):
        if shape.mesh_file is not None:
            name = f"meshes/{shape.name}{shape.mesh_file.suffix.lower()}"
            (folder / "meshes").mkdir(exist_ok=True)
            shutil.copyfile(shape.mesh_file, folder / name)
            item["file"] = name
    (folder / SCENE_FILE).write_text(yaml.safe_dump(raw, sort_keys=False))
