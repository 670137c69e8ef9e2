"""The lasers together against one after another, on the simulator's Fig. 10 scene.

The scene is simulated twice in the same run, with the same seed and path: one sweep per
position as an ambient frame and one frame per laser (the baseline), or as an ambient frame and
one frame with every laser on. Side by side: frames per camera per position; points per second
of capture (each camera at 30 frames/s, no settle time) and of triangulation (the median of
runs, PNG files to voxels); the 3D error of every point on a row with one true centre of its
laser (median, RMS, and how many lie over 1 and 10 mm off, where a line given the wrong laser
lands); and how many lines each cue gave a laser.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.figures import Figure
from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.simulator.record import simulate
from stripescan.simulator.truth_files import match_to_truth, read_true_stripes
from stripescan.workflows.session_triangulation import Triangulation, triangulate_session
from tests.conftest import SCENES

SCENE = SCENES / "fig10.yaml"
CAMERA_FPS = 30.0
RUNS = 3


def _measure(session: Path) -> tuple[Triangulation, float, dict[str, float]]:
    """The triangulation of ``session``, its median time (s) and its points' 3D errors."""
    results = [triangulate_session(session) for _ in range(RUNS)]
    result = results[0]
    points = result.points
    truth = read_true_stripes(session / "truth")
    matched, index = match_to_truth(points.seq, points.laser, points.line, truth)
    error = np.linalg.norm(points.points_mm[matched] - truth.points_mm[index], axis=1)
    errors = {
        "median": float(np.median(error)),
        "rms": float(np.sqrt(np.mean(error**2))),
        "over_1mm": float(np.count_nonzero(error > 1.0)),
        "over_10mm": float(np.count_nonzero(error > 10.0)),
    }
    return result, statistics.median(r.seconds for r in results), errors


def run() -> list[Figure]:
    scene = load_scene(SCENE)
    measured = {}
    with tempfile.TemporaryDirectory() as folder:
        for mode in ("sequential", "together"):
            session = Path(folder) / mode
            simulate(scene, session, together=mode == "together")
            reader = SessionReader(session)
            per_position = len(reader.frames) / len(reader.sweeps()) / len(reader.cameras)
            measured[mode] = (per_position, len(reader.sweeps()), *_measure(session))
    figures = []
    (seq_frames, sweeps, seq, seq_s, seq_error) = measured["sequential"]
    (frames, _, together, seconds, error) = measured["together"]
    figures.append(Figure("together_frames_per_position", frames, "frames/camera", seq_frames))
    capture = len(together.points) / (sweeps * frames / CAMERA_FPS)
    seq_capture = len(seq.points) / (sweeps * seq_frames / CAMERA_FPS)
    figures += [
        Figure("together_points", len(together.points), "points", len(seq.points), True),
        Figure("together_capture_points_per_s", capture, "points/s", seq_capture, True),
        Figure(
            "together_triangulation_points_per_s",
            len(together.points) / seconds,
            "points/s",
            len(seq.points) / seq_s,
            True,
        ),
    ]
    for name, value in error.items():
        unit = "points" if name.startswith("over") else "mm"
        figures.append(Figure(f"together_error_{name}", value, unit, seq_error[name]))
    for cue, count in sorted(together.labelled.items()):
        figures.append(Figure(f"together_lines_{cue.replace(' ', '_')}", count, "lines"))
    return figures
