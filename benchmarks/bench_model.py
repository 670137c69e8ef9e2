"""Modelling: the paper's Table 1 on the Fig. 10 fixture, the density floor ablation, and real
sensor clouds.

Table 1: the fixture's stripe images are triangulated into voxels, the CAD subtracted and the
obstacle voxels modelled at 50 … 250 nodes with the default replay configuration, over 8
seeds; each error measure (mm; the paper's measure to the patch's triangles, as the paper
defines it, and the strict point-to-mesh distance, each beside the paper's figure) is the mean
over the seeds with the standard deviation between seeds, and so are the coverage (the share of
obstacle voxels within one voxel of the mesh) and the objects found, the GNG's components
once its edges through the space the cameras saw empty are cut. The ablation runs the
same voxels with uniform sampling and with the plane-fit density at several floors, over
several seeds, and reports the mean point-to-mesh error and how often the two obstacles come
out as two clusters. Real clouds (PCL's, ../shared/data): the milk carton, and the mug once
the table plane is removed, voxelised like a scan.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from benchmarks.figures import Figure
from stripescan.config.replay_config import DensitySettings, ModelSettings, ReplayConfig
from stripescan.report.pictures import PAPER_ERROR_MM, PAPER_NODES
from stripescan.triangulation.free_space import FreeSpace
from stripescan.workflows.obstacle_models import load_cad, model_voxels
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SESSIONS
from tests.helpers.pcl_clouds import PCL, milk_seen, model_seen, mug_seen

FIG10 = SESSIONS / "fig10"
UNIFORM = None  # the ablation's name for sampling every point alike
FLOORS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, UNIFORM)
ABLATION_NODES = (50, 150, 250)
ABLATION_SEEDS = range(8)
TABLE_SEEDS = range(8)


def run() -> list[Figure]:
    triangulation = triangulate_session(FIG10)
    voxels, free = triangulation.grid.voxels().centroid_mm, triangulation.free_space()
    cad = load_cad(FIG10 / "truth" / "scene.yaml")
    figures = _table_1(voxels, free, cad)
    figures += _ablation(voxels, free, cad)
    if PCL.is_dir():
        figures += _real_clouds()
    return figures


def _table_1(points: np.ndarray, free: FreeSpace, cad) -> list[Figure]:
    runs = {}
    for seed in TABLE_SEEDS:
        model = replace(ModelSettings(), nodes=PAPER_NODES, seed=seed)
        config = replace(ReplayConfig(), model=model)
        modelling = model_voxels(points, cad, config, voxel_mm=10.0, free_space=free)
        runs[seed] = modelling.runs
    obstacle_voxels = float(modelling.obstacle.sum())
    figures = [Figure("model_fig10_obstacle_voxels", obstacle_voxels, "voxels")]
    for k, (n, paper) in enumerate(zip(PAPER_NODES, PAPER_ERROR_MM, strict=True)):
        errors = [seed_runs[k].model.error for seed_runs in runs.values()]
        clusters = [len(seed_runs[k].model.obstacles) for seed_runs in runs.values()]
        seconds = [seed_runs[k].seconds for seed_runs in runs.values()]
        paper_measure = [e.paper_mean_mm for e in errors]
        strict = [e.strict_mean_mm for e in errors]
        coverage = [100 * e.coverage for e in errors]
        figures += [
            Figure(f"model_fig10_{n}_paper_measure", np.mean(paper_measure), "mm", paper),
            Figure(f"model_fig10_{n}_paper_measure_seed_std", np.std(paper_measure), "mm"),
            Figure(f"model_fig10_{n}_point_to_mesh", np.mean(strict), "mm", baseline=paper),
            Figure(f"model_fig10_{n}_point_to_mesh_seed_std", np.std(strict), "mm"),
            Figure(f"model_fig10_{n}_coverage", np.mean(coverage), "%", higher_is_better=True),
            Figure(f"model_fig10_{n}_coverage_seed_std", np.std(coverage), "%"),
            Figure(
                f"model_fig10_{n}_quantisation",
                float(np.mean([e.quantisation_mean_mm for e in errors])),
                "mm",
            ),
            Figure(
                f"model_fig10_{n}_seeds_with_two_clusters",
                float(sum(c == 2 for c in clusters)),
                "seeds",
                higher_is_better=True,
            ),
            Figure(f"model_fig10_{n}_seconds", float(np.median(seconds)), "s"),
        ]
    return figures


def _ablation(points: np.ndarray, free: FreeSpace, cad) -> list[Figure]:
    figures = []
    for floor in FLOORS:
        # A floor far above every raw density draws the points uniformly.
        density = DensitySettings(floor=1e12 if floor is UNIFORM else floor)
        name = "uniform" if floor is UNIFORM else f"floor{floor:g}"
        errors, two = [], []
        for seed in ABLATION_SEEDS:
            model = ModelSettings(nodes=ABLATION_NODES, seed=seed)
            config = replace(ReplayConfig(), density=density, model=model)
            for run in model_voxels(points, cad, config, voxel_mm=10.0, free_space=free).runs:
                errors.append(run.model.error.strict_mean_mm)
                two.append(len(run.model.obstacles) == 2)
        figures += [
            Figure(f"model_ablation_{name}_point_to_mesh", float(np.mean(errors)), "mm"),
            Figure(f"model_ablation_{name}_two_clusters", float(np.mean(two)), "fraction"),
        ]
    return figures


def _real_clouds() -> list[Figure]:
    """Each cloud at the paper's node counts over the Table's seeds, its edges tested against
    the space the camera (at the cloud's origin) saw empty: the objects found, and the errors
    of seed 0."""
    figures = []
    for name, cloud in (("milk", milk_seen()), ("mug", mug_seen())):
        figures.append(Figure(f"model_{name}_voxels", float(len(cloud.voxels)), "voxels"))
        for n in PAPER_NODES:
            models = [model_seen(cloud, n, seed) for seed in TABLE_SEEDS]
            e = models[0].error
            prefix = f"model_{name}_{n}"
            whole = sum(len(model.obstacles) == 1 for model in models)
            figures += [
                Figure(
                    f"{prefix}_seeds_with_one_object", float(whole), "seeds", higher_is_better=True
                ),
                Figure(f"{prefix}_paper_measure", e.paper_mean_mm, "mm"),
                Figure(f"{prefix}_point_to_mesh", e.strict_mean_mm, "mm"),
                Figure(f"{prefix}_quantisation", e.quantisation_mean_mm, "mm"),
            ]
    return figures
