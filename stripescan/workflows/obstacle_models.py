"""The modelling stages of replay, from occupied voxels to obstacle models at each node count.

Voxels (their centroids, world frame, mm) → CAD subtraction (obstacle voxels are those farther
than ``cad.threshold_voxels`` voxels plus ``cad.registration_error_mm`` from every CAD
surface) → the plane-fit density of the obstacle voxels → a GNG model per requested node
count, its edges tested against the space the cameras saw empty (``free-space.ply``) → its
meshes. The library does the work (``modeling``); this runs it with a replay configuration,
times it and reports on it.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from stripescan.config.replay_config import ReplayConfig
from stripescan.config.scene import load_scene
from stripescan.modeling.cad import CadModel, subtract_cad
from stripescan.modeling.density import plane_fit_density
from stripescan.modeling.gng import GrowingNeuralGas
from stripescan.modeling.graph_objects import RayCrossings, SpaceEvidence
from stripescan.modeling.mesh_export import (
    cluster_colours,
    write_model_mesh,
    write_obstacle_meshes,
)
from stripescan.modeling.obstacles import ObstacleModel, model_obstacles
from stripescan.modeling.planning_scene import (
    PlannedObstacle,
    write_moveit_scene,
    write_stl,
    write_urdf,
)
from stripescan.modeling.volumes import obstacle_volumes
from stripescan.report.replay_report import error_table, modelling_report
from stripescan.triangulation.free_space import FREE_SPACE_PLY, read_free_space_ply
from stripescan.triangulation.ply import read_ply_fields
from stripescan.utils.atomic_files import write_text_atomic
from stripescan.utils.yaml_text import write_yaml
from stripescan.workflows.output_folder import REPORT_YAML, staged_output

ERRORS_MD = "errors.md"


@dataclass(frozen=True, eq=False)
class ModelRun:
    """The model at one requested node count, or why there is none (``note``)."""

    n_nodes: int
    model: ObstacleModel | None
    seconds: float
    note: str | None = None


@dataclass(frozen=True, eq=False)
class Modelling:
    """What the modelling stages made of (M, 3) voxel points (world, mm): the ``obstacle``
    (M,) mask, the density (K,) of the K obstacle points, one run per node count, the time of
    each stage (s), notes on the result, and ``problems``: the node counts asked for that could
    not be modelled, with fewer obstacle voxels than nodes (no obstacles at all is a note)."""

    points_mm: np.ndarray
    obstacle: np.ndarray
    threshold_mm: float
    density: np.ndarray
    runs: tuple[ModelRun, ...]
    seconds: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    problems: tuple[str, ...] = ()

    def obstacle_clusters(self) -> np.ndarray:
        """Each obstacle point's cluster (K,) in the model of the most nodes; -1 with none."""
        models = [run.model for run in self.runs if run.model is not None]
        if not models:
            return np.full(int(np.count_nonzero(self.obstacle)), -1)
        return max(models, key=lambda model: len(model.nodes_mm)).cluster_of_point


def load_cad(scene_path: str | Path) -> CadModel:
    """The known structure of a scene file: its shapes with ``role: cad``."""
    scene = load_scene(scene_path)
    return CadModel.from_shapes([shape for shape in scene.shapes if shape.role == "cad"])


def model_voxels(
    points_mm: np.ndarray,
    cad: CadModel | None,
    config: ReplayConfig,
    *,
    voxel_mm: float,
    free_space: RayCrossings | None = None,
    progress: Callable[[int, int], None] | None = None,
    networks: Mapping[int, GrowingNeuralGas] | None = None,
) -> Modelling:
    """Run the modelling stages on voxel points (M, 3) mm of ``voxel_mm`` voxels; ``cad`` None
    takes every voxel as an obstacle voxel; ``free_space`` the voxels the cameras saw empty
    (a :class:`FreeSpace`, or the free voxels of an occupancy map; None: the objects are what
    edge ageing leaves). ``progress`` is called with (done, total) node counts.

    ``networks``: by node count, a GNG to continue (for its own ``n_signals``) instead of one
    fitted anew: the model that grows during a scan (see :func:`model_obstacles`)."""
    points = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    seconds: dict[str, float] = {}
    notes: list[str] = []
    started = time.perf_counter()
    threshold_mm = config.cad.threshold_mm(voxel_mm)
    if cad is None:
        obstacle = np.ones(len(points), dtype=bool)
    else:
        obstacle = subtract_cad(points, cad, threshold_mm=threshold_mm).obstacle
    seconds["cad"] = time.perf_counter() - started
    obstacles = points[obstacle]

    started = time.perf_counter()
    neighbours = config.density.neighbours
    if len(obstacles) >= neighbours:
        density = plane_fit_density(obstacles, neighbours=neighbours, floor=config.density.floor)
    else:
        density = np.full(len(obstacles), 1.0 / max(len(obstacles), 1))
    seconds["density"] = time.perf_counter() - started
    min_points = max(1, math.ceil(config.model.min_obstacle_area_mm2 / voxel_mm**2))
    nothing = len(obstacles) < min_points
    if nothing:
        notes.append(
            f"no obstacles: {len(obstacles)} obstacle voxels, fewer than the smallest "
            f"obstacle ({min_points} voxels); the measurement holds nothing the CAD lacks"
        )

    if free_space is None and not nothing:
        notes.append(
            "no free-space evidence: the objects are the components GNG's edge ageing leaves, "
            "no edge tested against empty space"
        )
    evidence = None
    if free_space is not None:
        evidence = SpaceEvidence.of(free_space, points, config.model.clearance_voxels * voxel_mm)
    fit = partial(
        model_obstacles,
        density=density,
        random_state=config.model.seed,
        gng_params=config.gng,
        evidence=evidence,
        gap_mm=config.model.gap_voxels * voxel_mm,
        min_points=min_points,
        covered_mm=voxel_mm,  # a voxel within one voxel of the mesh is covered
    )
    runs = []
    for done, n_nodes in enumerate(config.model.nodes, start=1):
        gng = None if networks is None else networks[n_nodes]
        if nothing:
            runs.append(ModelRun(n_nodes, None, 0.0, "no obstacles to model"))
        else:
            runs.append(_run(obstacles, n_nodes, partial(fit, gng=gng)))
        if progress is not None:
            progress(done, len(config.model.nodes))
    seconds["gng"] = sum(run.seconds for run in runs)
    skipped = [f"{run.n_nodes} nodes: {run.note}" for run in runs if run.note]
    notes += skipped
    problems = () if nothing else tuple(skipped)
    return Modelling(
        points, obstacle, threshold_mm, density, tuple(runs), seconds, tuple(notes), problems
    )


def _run(points: np.ndarray, n_nodes: int, fit: Callable[..., ObstacleModel]) -> ModelRun:
    """The model of ``points`` at ``n_nodes`` by ``fit`` (:func:`model_obstacles` with the
    settings every node count shares), timed, or why there is none."""
    if len(points) < n_nodes:
        note = (
            f"not modelled: {len(points)} obstacle voxels are fewer than the nodes, and a node "
            "needs at least one voxel to describe"
        )
        return ModelRun(n_nodes, None, 0.0, note)
    started = time.perf_counter()
    model = fit(points, n_nodes)
    return ModelRun(n_nodes, model, time.perf_counter() - started)


def write_models(folder: Path, modelling: Modelling) -> list[dict[str, Any]]:
    """Per node count, ``model-N.ply`` (nodes, patches, cluster per vertex) and one mesh per
    obstacle, ``model-N-obstacle-KKK.ply``, and for a planner ``model-N.scene`` (MoveIt),
    ``model-N.urdf`` and per obstacle ``model-N-obstacle-KKK-{primitive,box,hull}.stl``
    (metres, world frame); returns the files written, node count by count."""
    points = modelling.points_mm[modelling.obstacle]
    written = []
    for run in modelling.runs:
        if run.model is None:
            continue
        model = run.model
        mesh = folder / f"model-{run.n_nodes}.ply"
        write_model_mesh(mesh, model.nodes_mm, model.triangles, model.cluster, model.edges)
        pieces = write_obstacle_meshes(
            folder,
            model.nodes_mm,
            model.triangles,
            model.cluster,
            model.edges,
            prefix=f"model-{run.n_nodes}-obstacle",
        )
        written.append(
            {
                "requested_nodes": run.n_nodes,
                "mesh": mesh.name,
                "obstacles": [Path(p).name for p in pieces],
                "planning": _write_planning(folder, f"model-{run.n_nodes}", model, points),
            }
        )
    return written


def _write_planning(
    folder: Path, stem: str, model: ObstacleModel, points: np.ndarray
) -> dict[str, Any]:
    """The planner's files of one model (see :func:`write_models`), by kind."""
    planned, meshes = [], []
    for obstacle in model.obstacles:
        if obstacle.primitive is None:
            continue
        name = f"{stem}-obstacle-{obstacle.cluster:03d}"
        colour = tuple(int(c) for c in cluster_colours(np.array([obstacle.cluster]))[0])
        planned.append(PlannedObstacle(name.replace("-", "_"), obstacle.primitive, colour))
        volumes = obstacle_volumes(points[model.cluster_of_point == obstacle.cluster],
                                   obstacle.primitive)  # fmt: skip
        for kind in ("primitive", "box", "hull"):
            write_stl(folder / f"{name}-{kind}.stl", *getattr(volumes, kind))
            meshes.append(f"{name}-{kind}.stl")
    write_moveit_scene(folder / f"{stem}.scene", stem.replace("-", "_"), planned)
    write_urdf(folder / f"{stem}.urdf", stem.replace("-", "_"), planned)
    return {"moveit_scene": f"{stem}.scene", "urdf": f"{stem}.urdf", "stl": meshes}


def model_voxel_file(
    voxels_path: str | Path,
    out: str | Path,
    config: ReplayConfig,
    *,
    cad_scene: str | Path | None = None,
    voxel_mm: float,
    free_space: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Modelling:
    """The modelling stages on the voxels of a PLY file (as ``stripescan triangulate`` writes
    it) of ``voxel_mm`` voxels, the CAD of ``cad_scene`` subtracted, the GNG's edges tested
    against the free space of the PLY file ``free_space`` (default: ``free-space.ply`` beside
    the voxels, when there is one), into the folder ``out``: the meshes of
    :func:`write_models`, ``errors.md`` and ``report.yaml``, written whole (``output_folder``);
    an earlier result of the same files is replaced, anything else refused.
    """
    voxels_path = Path(voxels_path)
    points, _ = read_ply_fields(voxels_path)
    free_path = voxels_path.with_name(FREE_SPACE_PLY) if free_space is None else Path(free_space)
    if free_space is None and not free_path.is_file():
        free_path = None
    free = None if free_path is None else read_free_space_ply(free_path, voxel_mm)
    cad = None if cad_scene is None else load_cad(cad_scene)
    modelling = model_voxels(
        points, cad, config, voxel_mm=voxel_mm, free_space=free, progress=progress
    )
    report = {
        "voxels": str(voxels_path),
        "free_space": None if free_path is None else str(free_path),
        "cad": None if cad_scene is None else str(cad_scene),
    }
    report.update(modelling_report(modelling))
    inputs = voxels_path.read_bytes() + (b"" if free_path is None else free_path.read_bytes())
    fingerprint = hashlib.sha256(inputs).hexdigest()[:16]
    report["session"] = {"fingerprint": fingerprint}
    with staged_output(out, fingerprint) as folder:
        report["files"] = write_models(folder, modelling)
        write_text_atomic(folder / ERRORS_MD, error_table(modelling))
        write_yaml(folder / REPORT_YAML, report)
    return modelling
