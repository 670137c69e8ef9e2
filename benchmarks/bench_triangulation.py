"""Triangulation of the bundled Fig. 10 session against the simulator's truth.

3D error of every point on a row with one true centre, per camera and laser (RMS, which the
few centres on the wrong side of a silhouette dominate, and median); occupied voxels against
the true voxels; and the stage's speed, frames per second, from PNG files to the voxel grid.
"""

from __future__ import annotations

import numpy as np

from benchmarks.figures import Figure
from stripescan.drivers.session import SessionReader
from stripescan.simulator.truth_files import match_to_truth, read_true_stripes, read_true_voxels
from stripescan.triangulation.voxels import compare_voxels
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SESSIONS

FIG10 = SESSIONS / "fig10"


def run() -> list[Figure]:
    reader = SessionReader(FIG10)
    result = triangulate_session(reader)
    truth = read_true_stripes(reader.truth_dir)
    points = result.points
    matched, index = match_to_truth(points.seq, points.laser, points.line, truth)
    error = np.linalg.norm(points.points_mm[matched] - truth.points_mm[index], axis=1)
    figures = []
    for k, camera in enumerate(spec.id for spec in reader.cameras):
        for laser in reader.lasers:
            here = (points.camera[matched] == k) & (points.laser[matched] == laser)
            name = f"triangulation_{camera}_laser{laser}"
            figures.append(Figure(f"{name}_rms", float(np.sqrt(np.mean(error[here] ** 2))), "mm"))
            figures.append(Figure(f"{name}_median", float(np.median(error[here])), "mm"))
    score = compare_voxels(result.grid.voxels().ijk, read_true_voxels(reader.truth_dir))
    figures += [
        Figure("triangulation_points_over_1mm", float(np.count_nonzero(error > 1.0)), "points"),
        Figure("triangulation_voxel_iou", score.iou, "fraction"),
        Figure("triangulation_voxel_precision", score.precision, "fraction"),
        Figure("triangulation_voxel_recall", score.recall, "fraction"),
        Figure("triangulation_frames_per_s", result.frames / result.seconds, "frames/s"),
        Figure("triangulation_points_per_s", len(points) / result.seconds, "points/s"),
    ]
    return figures
