"""Batch replay on Dask distributed: the same sessions replayed one after another in this
process and on a LocalCluster of this machine's cores, side by side (the ratio is the
speed-up); the cost of the cluster itself — its start-up, and the time a trivial task takes
through it; and the Fig. 10 session's triangulation serial and in chunks. The batch runs on
small simulated sessions of 3 sweeps and on four copies of the bundled 23-sweep session,
whose serial replays each decode their PNGs on the idle core (``SessionReader.read_ahead``).

Each side runs the batch once and then three times more, and the median of those three is
compared. The first batch on new workers is a figure of its own, as every `stripescan replay`
on a local cluster runs one; the workers' warm-up (``batch_replay.warm_up``) is in the
cluster's start-up. Without the cluster extra there is nothing to measure.
"""

from __future__ import annotations

import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from benchmarks.figures import Figure
from stripescan.config.replay_config import PictureSettings, ReplayConfig
from stripescan.config.scene import load_scene
from stripescan.simulator.record import simulate
from stripescan.workflows import batch_replay as batch
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SESSIONS
from tests.helpers.simulated import short_scene

N_SESSIONS = 4
REPEATS = 3
SWEEPS = 3
NO_PICTURES = ReplayConfig(pictures=PictureSettings("none"))
TRIVIAL_TASKS = 200
ROUND_TRIPS = 20
CHUNK_SWEEPS = 6

if TYPE_CHECKING:
    from distributed import Client


def run() -> list[Figure]:
    if not batch.have_dask():
        print(
            f"bench_batch: skipped, Dask is not installed ({batch.INSTALL_HINT})", file=sys.stderr
        )
        return []
    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as folder:
        sessions = _sessions(Path(folder))
        copies = _fig10_copies(Path(folder))
        _, serial = _batch_seconds(sessions, Path(folder) / "serial", client=None)
        _, copies_serial = _batch_seconds(copies, Path(folder) / "copies-serial", client=None)
        started = time.perf_counter()
        with batch.cluster_client(workers=workers) as client:
            startup = time.perf_counter() - started
            cold, spread = _batch_seconds(sessions, Path(folder) / "cluster", client=client)
            _, copies_spread = _batch_seconds(
                copies, Path(folder) / "copies-cluster", client=client
            )
            overhead, round_trip = _task_overhead(client)
            started = time.perf_counter()
            triangulate_session(SESSIONS / "fig10")
            alone = time.perf_counter() - started
            started = time.perf_counter()
            batch.triangulate_in_chunks(client, SESSIONS / "fig10", chunk_sweeps=CHUNK_SWEEPS)
            chunked = time.perf_counter() - started
    name = f"batch_{N_SESSIONS}_sessions"
    return [
        Figure(f"{name}_serial", serial, "s"),
        Figure(f"{name}_on_{workers}_workers", spread, "s", baseline=serial),
        Figure(f"batch_local_cluster_startup_{workers}_workers", startup, "s"),
        Figure(f"{name}_on_{workers}_new_workers", cold, "s", baseline=serial),
        Figure(f"batch_{N_SESSIONS}_fig10_copies_serial", copies_serial, "s"),
        Figure(
            f"batch_{N_SESSIONS}_fig10_copies_on_{workers}_workers",
            copies_spread,
            "s",
            baseline=copies_serial,
        ),
        Figure("batch_task_overhead", 1000 * overhead, "ms/task"),
        Figure("batch_task_round_trip", 1000 * round_trip, "ms"),
        Figure(
            f"batch_fig10_triangulation_in_chunks_of_{CHUNK_SWEEPS}", chunked, "s", baseline=alone
        ),
    ]


def _sessions(folder: Path) -> list[Path]:
    """N_SESSIONS small simulated sessions of SWEEPS sweeps, each of its own noise seed."""
    sessions = []
    for seed in range(N_SESSIONS):
        scene_folder = folder / f"scene-{seed}"
        scene_folder.mkdir()
        simulate(
            load_scene(short_scene(scene_folder, sweeps=SWEEPS, seed=seed)), folder / f"s{seed}"
        )
        sessions.append(folder / f"s{seed}")
    return sessions


def _fig10_copies(folder: Path) -> list[Path]:
    """N_SESSIONS copies of the bundled Fig. 10 session (23 sweeps, PNG), each its own folder."""
    copies = []
    for k in range(N_SESSIONS):
        copies.append(Path(shutil.copytree(SESSIONS / "fig10", folder / f"fig10-{k}")))
    return copies


def _batch_seconds(
    sessions: list[Path], out: Path, *, client: Client | None
) -> tuple[float, float]:
    """The wall times (s) of the batch of ``sessions``: the first, which warms the processes
    up (imports, numba compilation), and the median of REPEATS after it (the client, the
    scheduler and the workers share the cores, and the odd run is slowed)."""
    seconds = []
    for run in range(1 + REPEATS):
        jobs = [(session, out / str(run) / session.name) for session in sessions]
        started = time.perf_counter()
        outcomes = batch.replay_batch(jobs, NO_PICTURES, client=client)
        seconds.append(time.perf_counter() - started)
        failed = [outcome.error for outcome in outcomes if outcome.error is not None]
        if failed:
            raise RuntimeError(f"the benchmark's batch failed: {failed}")
    return seconds[0], statistics.median(seconds[1:])


def _task_overhead(client: Client) -> tuple[float, float]:
    """Seconds per trivial task when TRIVIAL_TASKS run through the cluster at once, and the
    median round trip of one submitted and awaited alone."""
    started = time.perf_counter()
    client.gather(client.map(abs, range(-TRIVIAL_TASKS, 0), pure=False))
    per_task = (time.perf_counter() - started) / TRIVIAL_TASKS
    trips = []
    for _ in range(ROUND_TRIPS):
        started = time.perf_counter()
        client.submit(abs, -1, pure=False).result()
        trips.append(time.perf_counter() - started)
    return per_task, statistics.median(trips)
