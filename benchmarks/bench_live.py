"""Live scanning: the robot's clock and poses over TCP, and the model that grows sweep by sweep.

- Clock offset: the offset PoseStream measures to the robot emulator (its clock 7.65 s ahead),
  against the emulator's true offset; the median error of 9 connections, and the round trip.
- Poses in motion: the streamed pose at a frame time against where the emulator's flange truly
  was then, over 100 frame times while it moves at up to 375 mm/s; the median and maximum.
- The growing model on the Fig. 10 session, taken in sweep by sweep at 50 and 250 nodes: the
  median time of an update (triangulating the sweep, the occupancy, CAD subtraction, density
  and the continued GNGs), beside the strongest alternative, modelling the voxels so far from
  scratch after a sweep (median over every fourth sweep); and the final model's error beside
  the replay's (the mean of 8 seeds, the same voxels in one fit).
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.figures import Figure
from stripescan.config.replay_config import ReplayConfig
from stripescan.drivers.emulator.robot_emulator import RobotEmulator
from stripescan.drivers.robots.pose_stream import PoseStream
from stripescan.drivers.robots.robot import pose_distance
from stripescan.workflows.live_model import LiveModel
from stripescan.workflows.obstacle_models import load_cad, model_voxels
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SCENES, SESSIONS

OFFSET_NS = 7_654_321_012_345
START = (500.0, 250.0, 1000.0, 1.0, 0.0, 0.0, 0.0)
CONNECTIONS = 9
FRAMES = 100
NODES = (50, 250)
CONFIG = replace(ReplayConfig(), model=replace(ReplayConfig().model, nodes=NODES))
REPLAY_SEEDS = range(8)
REFIT_EVERY = 4


def _clock_figures() -> list[Figure]:
    errors, trips = [], []
    with RobotEmulator(START, clock_offset_ns=OFFSET_NS) as robot:
        for _ in range(CONNECTIONS):
            with PoseStream(robot.address) as stream:
                clock = stream.clock()
                errors.append(abs(clock.offset_ns - OFFSET_NS) / 1000)
                trips.append(clock.round_trip_ns / 1000)
        with PoseStream(robot.address) as stream:
            robot.move_to((800.0, 250.0, 1000.0, *START[3:]))
            misses = []
            for _ in range(FRAMES):
                t_ns = time.monotonic_ns()
                misses.append(pose_distance(stream.pose_at(t_ns), robot.pose_now(t_ns))[0])
                time.sleep(0.01)
    return [
        Figure("live_clock_offset_error", statistics.median(errors), "µs"),
        Figure("live_clock_round_trip", statistics.median(trips), "µs"),
        Figure("live_pose_error_in_motion_median", 1000 * statistics.median(misses), "µm"),
        Figure("live_pose_error_in_motion_max", 1000 * max(misses), "µm"),
    ]


def _model_figures() -> list[Figure]:
    cad = load_cad(SCENES / "fig10.yaml")
    triangulation = triangulate_session(SESSIONS / "fig10")
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "fig10"
        shutil.copytree(SESSIONS / "fig10", session)
        sweeps = len(np.unique(triangulation.points.sweep))
        live = LiveModel(session, CONFIG, cad=cad, sweeps=sweeps)
        updates, refits = [], []
        for sweep in range(sweeps):
            update = live.update(sweep)
            updates.append(update.seconds)
            if sweep % REFIT_EVERY == REFIT_EVERY - 1:
                voxels = live.grid.voxels()
                started = time.perf_counter()
                model_voxels(
                    voxels.centroid_mm, cad, CONFIG, voxel_mm=10.0, free_space=live.occupancy
                )
                refits.append(time.perf_counter() - started)
    replayed = {n: [] for n in NODES}
    voxels = triangulation.grid.voxels()
    for seed in REPLAY_SEEDS:
        config = replace(CONFIG, model=replace(CONFIG.model, seed=seed))
        modelling = model_voxels(
            voxels.centroid_mm, cad, config, voxel_mm=10.0, free_space=triangulation.free_space()
        )
        for run in modelling.runs:
            replayed[run.n_nodes].append(run.model.error.paper_mean_mm)
    figures = [
        Figure(
            "live_model_update_per_sweep",
            1000 * statistics.median(updates),
            "ms",
            baseline=1000 * statistics.median(refits),
        )
    ]
    for run in update.modelling.runs:
        figures.append(
            Figure(
                f"live_model_fig10_{run.n_nodes}_paper_measure",
                run.model.error.paper_mean_mm,
                "mm",
                baseline=float(np.mean(replayed[run.n_nodes])),
            )
        )
        figures.append(
            Figure(
                f"live_model_fig10_{run.n_nodes}_objects",
                len(run.model.obstacles),
                "objects",
                higher_is_better=True,
            )
        )
    return figures


def run() -> list[Figure]:
    return _clock_figures() + _model_figures()
