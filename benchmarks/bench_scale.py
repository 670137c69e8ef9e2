"""Scale: a simulated robot cell of 4 m x 4 m x 2 m at 10 mm, about 100,000 obstacle voxels,
modelled with 5,000 to 20,000 nodes.

The cell is a floor (the CAD) with sixteen boxes and cylinders, 0.4-0.7 m across and
0.6-1.2 m tall, on a 1 m grid; the sensor rasters it at 2 m in two rows of 20 mm steps, one
laser after another, its images stored as Netpbm. ``stripescan replay`` runs on it as a whole
process without pictures, once (it takes over a minute): its wall time, peak memory (resident
set) and each stage's time.

How each stage's cost grows, as the exponent k of cost ~ size^k between two sizes (1 is
linear): the triangulation in frames (the first half of the sweeps against all of them),
the density in obstacle voxels (those with x below the median against all) and the model
in nodes (the GNG, its clusters, patches and errors at 5,000, 10,000 and 20,000 nodes, a
least-squares line through the logs); the in-process timings are medians of 3 runs.
"""

from __future__ import annotations

import resource
import tempfile
from pathlib import Path

import numpy as np
import yaml

from benchmarks.bench_replay import replay_process
from benchmarks.figures import Figure
from benchmarks.timing import median_seconds
from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.modeling.density import plane_fit_density
from stripescan.simulator.record import simulate
from stripescan.triangulation.ply import read_ply_fields
from stripescan.workflows.session_triangulation import triangulate_session

NODES = (5000, 10000, 20000)
RUNS = 3  # of each in-process timing; the whole replay, 80 s, runs once
STEP_MM = 20.0
GRID_MM = (500.0, 1500.0, 2500.0, 3500.0)
FLOOR_MM = 15.0


def cell_scene(path: Path) -> Path:
    """The 4 m x 4 m x 2 m cell's scene file, written at ``path``."""
    shapes: list[dict] = [
        {"name": "floor", "kind": "plate", "size_mm": [4000, 4000, FLOOR_MM], "role": "cad",
         "albedo": 0.45, "pose": {"position_mm": [2000, 2000, FLOOR_MM / 2]}},
    ]  # fmt: skip
    for i, x in enumerate(GRID_MM):
        for j, y in enumerate(GRID_MM):
            height = 600.0 + 200.0 * ((i + 2 * j) % 4)
            # Half a millimetre above the floor: a face between voxel faces fills one layer.
            centre = [x, y, FLOOR_MM + height / 2 + 0.5]
            pose = {"position_mm": centre, "rotation_deg": [0, 0, 15 * (i + j)]}
            if (i + j) % 2 == 0:
                side = 500.0 + 100.0 * ((i * j) % 3)
                shape = {"kind": "box", "size_mm": [side, side, height], "pose": pose}
            else:
                diameter = 400.0 + 100.0 * ((i + j) % 3)
                shape = {"kind": "cylinder", "size_mm": [diameter, height], "pose": pose}
            shapes.append({"name": f"obstacle-{i}{j}", "role": "obstacle", "albedo": 0.6, **shape})
    scene = {
        "format_version": 1,
        "name": "cell-4x4x2",
        "seed": 4,
        "workspace": {"origin_mm": [0, 0, 0], "size_mm": [4000, 4000, 2000], "voxel_mm": 10},
        "shapes": shapes,
        # The bundled scene's quiet sensor.
        "imaging": {"ambient_dn": 16, "full_well_e": 16000, "read_noise_dn": 0.3},
        # At 2 m the three stripes lie about 800 mm apart and 2.3 m long: two rows cover the
        # cell, and sensor positions from 0.8 to 3.2 m lay a stripe every 20 mm over it.
        "path": {"kind": "raster", "height_mm": 2000, "tilt_deg": 25,
                 "x_mm": [800, 3200], "step_mm": STEP_MM, "y_mm": [-300, 1700]},
    }  # fmt: skip
    path.write_text(yaml.safe_dump(scene, sort_keys=False))
    return path


def _exponent(sizes: list[float], seconds: list[float]) -> float:
    """k of seconds ~ size^k: the slope of the least-squares line through the logs."""
    return float(np.polyfit(np.log(sizes), np.log(seconds), 1)[0])


def run() -> list[Figure]:
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "cell"
        scene = load_scene(cell_scene(Path(folder) / "cell.yaml"))
        simulated = simulate(scene, session, images="netpbm")
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        seconds, report = replay_process(
            session, Path(folder) / "replay", "--no-pictures", "--nodes", ",".join(map(str, NODES))
        )
        # ru_maxrss of children is the largest of any so far: this replay's, when above before.
        peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        reader = SessionReader(session)
        sweeps = sorted(reader.sweeps())
        half = sweeps[: len(sweeps) // 2]
        frames = [sum(len(reader.sweeps()[s]) for s in half), len(reader)]
        by_frames = [
            median_seconds(lambda: triangulate_session(reader, sweeps=half), RUNS),
            median_seconds(lambda: triangulate_session(reader), RUNS),
        ]
        points, _ = read_ply_fields(Path(folder) / "replay" / "obstacles.ply")
        west = points[points[:, 0] < np.median(points[:, 0])]
        by_voxels = [
            median_seconds(lambda: plane_fit_density(west), RUNS),
            median_seconds(lambda: plane_fit_density(points), RUNS),
        ]
    stages = report["stages"]
    models = {model["requested_nodes"]: model for model in report["models"]}
    figures = [
        Figure("scale_cell_frames", float(len(reader)), "frames"),
        Figure("scale_cell_true_obstacle_voxels", float(simulated.obstacle_voxels), "voxels"),
        Figure("scale_cell_voxels", float(stages["voxels"]["occupied"]), "voxels"),
        Figure("scale_cell_obstacle_voxels", float(stages["cad"]["kept"]), "voxels"),
        Figure("scale_cell_replay_total", seconds, "s"),
    ]
    if peak_kib > before:
        figures.append(Figure("scale_cell_replay_peak_memory", peak_kib / 1024, "MiB"))
    for stage in ("triangulation", "cad", "density", "gng", "free_space", "output"):
        figures.append(Figure(f"scale_cell_{stage}", float(stages[stage]["seconds"]), "s"))
    for nodes in NODES:
        model, error = models[nodes], models[nodes]["error"]
        name = f"scale_cell_{nodes}_nodes"
        figures += [
            Figure(f"{name}_model", float(model["seconds"]), "s"),
            Figure(f"{name}_grown", float(model["n_nodes"]), "nodes"),
            Figure(f"{name}_paper_measure", float(error["paper_mean_mm"]), "mm"),
            Figure(f"{name}_coverage", float(error["coverage"]), "fraction"),
            Figure(f"{name}_objects", float(model["n_clusters"]), "objects"),
        ]
    model_seconds = [float(models[n]["seconds"]) for n in NODES]
    figures += [
        Figure("scale_triangulation_exponent_in_frames", _exponent(frames, by_frames), "k"),
        Figure(
            "scale_density_exponent_in_voxels", _exponent([len(west), len(points)], by_voxels), "k"
        ),
        Figure("scale_model_exponent_in_nodes", _exponent(list(NODES), model_seconds), "k"),
        Figure("scale_triangulation_per_frame", 1000 * by_frames[1] / frames[1], "ms/frame"),
        Figure("scale_model_per_node", 1000 * model_seconds[-1] / NODES[-1], "ms/node"),
    ]
    return figures


if __name__ == "__main__":
    for figure in run():
        print(figure.line())
