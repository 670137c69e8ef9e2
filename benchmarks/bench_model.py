"""Modelling: the paper's Table 1 on the Fig. 10 fixture, the density floor ablation, and real
sensor clouds.

Table 1: the fixture's stripe images are triangulated into voxels, the CAD subtracted and the
obstacle voxels modelled at 50 … 250 nodes with the default replay configuration; each of the
three error measures (mm) and the clusters found are printed, the paper's measure beside the
paper's figure. The ablation runs the same voxels with uniform sampling and with the plane-fit
density at several floors, over several seeds, and reports the mean point-to-mesh error and
how often the two obstacles come out as two clusters. Real clouds (PCL's, ../shared/data): the
milk carton, and the mug once the table plane is removed, voxelised like a scan.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from benchmarks.figures import Figure
from stripescan.config.replay_config import DensitySettings, ModelSettings, ReplayConfig
from stripescan.report.pictures import PAPER_ERROR_MM, PAPER_NODES
from stripescan.workflows.obstacle_models import load_cad, model_voxels
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SESSIONS
from tests.helpers.pcl_clouds import PCL, VOXEL_MM, milk_voxels, mug_voxels

FIG10 = SESSIONS / "fig10"
UNIFORM = None  # the ablation's name for sampling every point alike
FLOORS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, UNIFORM)
ABLATION_NODES = (50, 150, 250)
ABLATION_SEEDS = range(8)


def run() -> list[Figure]:
    voxels = triangulate_session(FIG10).grid.voxels()
    cad = load_cad(FIG10 / "truth" / "scene.yaml")
    figures = _table_1(voxels.centroid_mm, cad)
    figures += _ablation(voxels.centroid_mm, cad)
    if PCL.is_dir():
        figures += _real_clouds()
    return figures


def _table_1(points: np.ndarray, cad) -> list[Figure]:
    config = replace(ReplayConfig(), model=replace(ModelSettings(), nodes=PAPER_NODES))
    modelling = model_voxels(points, cad, config, voxel_mm=10.0)
    figures = [Figure("model_fig10_obstacle_voxels", float(modelling.obstacle.sum()), "voxels")]
    for run, paper in zip(modelling.runs, PAPER_ERROR_MM, strict=True):
        e, n = run.model.error, run.n_nodes
        figures += [
            Figure(f"model_fig10_{n}_paper_measure", e.paper_mean_mm, "mm", baseline=paper),
            Figure(f"model_fig10_{n}_paper_measure_std", e.paper_std_mm, "mm"),
            Figure(f"model_fig10_{n}_point_to_mesh", e.strict_mean_mm, "mm", baseline=paper),
            Figure(f"model_fig10_{n}_point_to_mesh_std", e.strict_std_mm, "mm"),
            Figure(f"model_fig10_{n}_quantisation", e.quantisation_mean_mm, "mm"),
            Figure(f"model_fig10_{n}_clusters", float(len(run.model.obstacles)), "clusters"),
            Figure(f"model_fig10_{n}_seconds", run.seconds, "s"),
        ]
    return figures


def _ablation(points: np.ndarray, cad) -> list[Figure]:
    figures = []
    for floor in FLOORS:
        # A floor far above every raw density draws the points uniformly.
        density = DensitySettings(floor=1e12 if floor is UNIFORM else floor)
        name = "uniform" if floor is UNIFORM else f"floor{floor:g}"
        errors, two = [], []
        for seed in ABLATION_SEEDS:
            model = ModelSettings(nodes=ABLATION_NODES, seed=seed)
            config = replace(ReplayConfig(), density=density, model=model)
            for run in model_voxels(points, cad, config, voxel_mm=10.0).runs:
                errors.append(run.model.error.strict_mean_mm)
                two.append(len(run.model.obstacles) == 2)
        figures += [
            Figure(f"model_ablation_{name}_point_to_mesh", float(np.mean(errors)), "mm"),
            Figure(f"model_ablation_{name}_two_clusters", float(np.mean(two)), "fraction"),
        ]
    return figures


def _real_clouds() -> list[Figure]:
    figures = []
    for name, voxels in (("milk", milk_voxels()), ("mug", mug_voxels())):
        config = replace(ReplayConfig(), model=replace(ModelSettings(), nodes=(50, 100, 250)))
        modelling = model_voxels(voxels, None, config, voxel_mm=VOXEL_MM)
        figures.append(Figure(f"model_{name}_voxels", float(len(voxels)), "voxels"))
        for run in modelling.runs:
            e = run.model.error
            prefix = f"model_{name}_{run.n_nodes}"
            figures += [
                Figure(f"{prefix}_clusters", float(len(run.model.obstacles)), "clusters"),
                Figure(f"{prefix}_paper_measure", e.paper_mean_mm, "mm"),
                Figure(f"{prefix}_point_to_mesh", e.strict_mean_mm, "mm"),
                Figure(f"{prefix}_quantisation", e.quantisation_mean_mm, "mm"),
            ]
    return figures
