"""Batch replay: many recorded sessions, and the sweeps of one large session, on Dask distributed.

Two levels of parallelism, both as Dask tasks:

- each session is one task, :func:`replay_session`, which runs the whole replay of
  :mod:`stripescan.workflows.replay` on one worker — modelling included — and returns a small
  :class:`SessionOutcome`;
- a session of more than ``chunk_sweeps`` sweeps first has its stripe extraction and
  triangulation split into chunks of whole sweeps (a sweep's laser frames need its ambient
  frame, and the cameras are cross-checked within a sweep), one task each; the session's task
  merges their voxel grids (``session_triangulation.merge_triangulations``: the hit counts of
  a serial run exactly, its centroids to float rounding) and models the result.

Tasks take file paths, configuration and the chunks' points and grids (numpy arrays), never
Open3D objects, and every task is idempotent: a replay writes its folder under a temporary
name and renames it when whole (:mod:`stripescan.workflows.output_folder`), so a task that is
retried (``retries``, for errors it raised) or run again after its worker was lost (which
Dask's scheduler does by itself) leaves one correct result.

A session that fails — an unreadable session, a missing calibration, anything a task raises —
fails alone: the others go on, and its :class:`SessionOutcome` carries the error message.

Dask is an optional extra (``pip install 'stripescan[cluster]'``); without it, and without a
client, :func:`replay_batch` replays the sessions one after another in this process.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from stripescan.config.replay_config import ReplayConfig, TriangulationSettings
from stripescan.drivers.session import SessionReader
from stripescan.workflows.replay import replay
from stripescan.workflows.session_triangulation import (
    Triangulation,
    merge_triangulations,
    triangulate_session,
)

if TYPE_CHECKING:
    from distributed import Client, Future

INSTALL_HINT = "pip install 'stripescan[cluster]'"
"""How to install Dask distributed, for the messages that need it."""

T = TypeVar("T")

CHUNK_SWEEPS = 16
"""Sweeps per triangulation task of a large session (the bundled Fig. 10 session has 23)."""


@dataclass(frozen=True)
class SessionOutcome:
    """One session of a batch: where its results went and what they hold, or why it failed.

    ``voxels`` is the number of occupied voxels; ``obstacles`` the obstacles of the model of the
    most nodes; ``errors_mm`` (requested node count, the paper's modelling error in mm, or None
    where no model was made) per node count; ``problems`` those the report lists;
    ``seconds`` the work on the session (its task's and its chunks' wall times added, s).
    ``error`` is the message of a session that failed, which has no results.
    """

    session: Path
    out: Path
    voxels: int = 0
    obstacles: int = 0
    errors_mm: tuple[tuple[int, float | None], ...] = ()
    problems: tuple[str, ...] = ()
    seconds: float | None = None
    error: str | None = None

    @property
    def status(self) -> str:
        """``failed``, ``problems`` (finished, but the report lists problems) or ``ok``."""
        if self.error is not None:
            return "failed"
        return "problems" if self.problems else "ok"

    @classmethod
    def failed(cls, session: str | Path, out: str | Path, error: BaseException) -> SessionOutcome:
        """The outcome of a session whose replay raised ``error``."""
        return cls(Path(session), Path(out), error=f"{type(error).__name__}: {error}")


def have_dask() -> bool:
    """Whether Dask distributed can be imported (the ``cluster`` extra is installed)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


@contextmanager
def cluster_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Client]:
    """A Dask client of the scheduler at ``scheduler`` (``tcp://host:8786``), or else of a
    ``LocalCluster`` of ``workers`` worker processes on this machine (default one per core),
    which is closed when the block ends. ValueError when the scheduler cannot be reached, or
    when both are given (a scheduler's workers are its own)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise ValueError("a scheduler has workers of its own: give a scheduler or workers")
        try:
            client = Client(scheduler)
        except OSError as error:
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler}: {error}") from None
        with client:
            _register_warm_up(client)
            yield client
        return
    if workers is not None and workers < 1:
        raise ValueError(f"a local cluster needs at least one worker, got {workers}")
    # One single-threaded process per core: the stages are CPU-bound and partly hold the GIL.
    # A task's error comes back in its session's outcome; the workers' log would say it twice.
    # Whoever reaches a scheduler can run code on its workers: the local one listens on the
    # loopback interface only.
    # Dask's profiler samples each running task's stack every 10 ms, which a replay, all CPU
    # and most of it Python, pays for (about 8 % of its time); no one reads that profile.
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 for its workers, so that glibc hands
    # freed memory back at once: a worker holding data for days wants that, but a replay frees
    # and takes again a frame's arrays hundreds of times, and each time faulted its pages in
    # anew (the stripe pass took 10 times as long, and a Netpbm copy of the Fig. 10 session
    # 0.99 s to replay against 0.80 s without it).
    # The workers of a batch hold nothing between tasks.
    settings = {
        "distributed.worker.profile.enabled": False,
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    }
    try:
        with (
            dask.config.set(settings),
            LocalCluster(
                n_workers=(os.cpu_count() or 1) if workers is None else workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.CRITICAL,
            ) as cluster,
            Client(cluster) as client,
        ):
            _register_warm_up(client)
            _register_one_core_each(client)
            yield client
    finally:
        _stop_resource_tracker()


def warm_up() -> None:
    """Make this process ready to replay: OpenCV on one thread (a worker is one core's), the
    replay's modules imported, and numba's compiled kernels loaded from their cache by a
    first call of each on a few pixels and points: what the first session on a new worker
    would otherwise pay for (about 2 s)."""
    import cv2
    import numpy as np

    from stripescan.modeling.gng import GrowingNeuralGas
    from stripescan.triangulation.free_space import FreeSpace
    from stripescan.triangulation.stripes import extract_stripe
    from stripescan.triangulation.voxels import Lattice

    cv2.setNumThreads(1)
    frame = np.zeros((24, 32), np.uint8)
    frame[:, 14:19] = (40, 120, 200, 120, 40)
    extract_stripe(frame, np.zeros_like(frame))
    rng = np.random.default_rng(0)
    points = rng.uniform(0.0, 100.0, (64, 3))
    GrowingNeuralGas(4, n_signals=200, random_state=0).fit(points)
    FreeSpace.carve(np.zeros((4, 3)), points[:4], Lattice())


def _register_warm_up(client: Client) -> None:
    """Run :func:`warm_up` on every worker of ``client``'s cluster as it joins, those there
    now included (a Dask worker plugin: once per worker process)."""
    from distributed import WorkerPlugin

    class WarmUp(WorkerPlugin):
        name = "stripescan-warm-up"

        def setup(self, worker: object) -> None:
            warm_up()

    client.register_plugin(WarmUp())


def _register_one_core_each(client: Client) -> None:
    """Keep each worker of a local cluster on a core of its own, the ``name``-th of this
    process's cores (a Dask worker plugin, so a worker the nanny starts again keeps its
    core). Left to move, the workers of four 3-sweep replays on two cores took 0.47-0.52 s a
    session side by side; kept apart, 0.45 s, against 0.43 s for one alone."""
    from distributed import WorkerPlugin

    if not (hasattr(os, "sched_setaffinity") and os.path.isdir("/proc/self/task")):
        return
    cores = sorted(os.sched_getaffinity(0))

    class OneCoreEach(WorkerPlugin):
        name = "stripescan-one-core-each"

        def setup(self, worker: object) -> None:
            index = getattr(worker, "name", None)
            if not isinstance(index, int):
                return
            # Every thread of the process (Linux keeps affinity per thread): the event
            # loop's, and the task thread's if it has started.
            for thread in os.listdir("/proc/self/task"):
                os.sched_setaffinity(int(thread), {cores[index % len(cores)]})

    client.register_plugin(OneCoreEach())


def _stop_resource_tracker() -> None:
    """Stop and reap the process multiprocessing started to track the workers' resources: it
    would otherwise outlive the command until its pipe closes at exit, a process left behind
    in the command's group. (A private method, CPython's own tests use it; absent, nothing is
    done.) A later spawn starts the tracker again."""
    from multiprocessing import resource_tracker

    stop = getattr(resource_tracker._resource_tracker, "_stop", None)
    if stop is not None:
        stop()


def output_folders(sessions: Sequence[str | Path], out: str | Path) -> list[Path]:
    """Where each session's results go: ``out`` itself for one session, and for several,
    ``out``/<the session folder's name>; ValueError when two sessions share a name."""
    out = Path(out)
    if len(sessions) == 1:
        return [out]
    names = [Path(session).resolve().name for session in sessions]
    shared = sorted({name for name in names if names.count(name) > 1})
    if shared:
        raise ValueError(
            f"the results of each session go to {out}/<its folder's name>, and more than one "
            f"session is named {', '.join(shared)}"
        )
    return [out / name for name in names]


def sweep_chunks(session: str | Path, chunk_sweeps: int) -> list[tuple[int, ...]]:
    """The sweep numbers of ``session`` in runs of ``chunk_sweeps`` (the last one shorter), in
    sweep order; one run of them all when ``chunk_sweeps`` is 0."""
    if chunk_sweeps < 0:
        raise ValueError(f"chunk_sweeps must be 0 (no chunks) or more, got {chunk_sweeps}")
    sweeps = tuple(SessionReader(session).sweeps())
    size = chunk_sweeps or max(len(sweeps), 1)
    return [sweeps[start : start + size] for start in range(0, len(sweeps), size)]


def replay_session(
    session: str | Path,
    out: str | Path,
    config: ReplayConfig,
    *,
    cad_scene: str | Path | None = None,
    chunks: Sequence[Triangulation] = (),
) -> SessionOutcome:
    """Replay ``session`` into ``out`` (:func:`stripescan.workflows.replay.replay`), from the
    triangulations of ``chunks`` of its sweeps when given (all of them, in sweep order), and
    say how it went: the task of one session."""
    started = time.perf_counter()
    triangulation = merge_triangulations(chunks) if chunks else None
    result = replay(session, out, config, cad_scene=cad_scene, triangulation=triangulation)
    seconds = time.perf_counter() - started
    if triangulation is not None:
        seconds += triangulation.seconds
    return _outcome(Path(session), Path(out), result.report, result.problems, seconds)


def triangulate_in_chunks(
    client: Client,
    session: str | Path,
    settings: TriangulationSettings = TriangulationSettings(),  # noqa: B008 - frozen
    *,
    chunk_sweeps: int = CHUNK_SWEEPS,
    retries: int = 0,
) -> Triangulation:
    """The triangulation of ``session`` (with its recorded calibration), its sweeps split into
    tasks of ``chunk_sweeps`` on ``client``'s cluster and merged here: the grid of a serial
    :func:`~stripescan.workflows.session_triangulation.triangulate_session`, hit for hit."""
    session = Path(session).absolute()  # for a worker in another folder
    futures = _submit_chunks(
        client, session, settings, sweep_chunks(session, chunk_sweeps), retries
    )
    return merge_triangulations(client.gather(futures))


def replay_batch(
    jobs: Sequence[tuple[str | Path, str | Path]],
    config: ReplayConfig = ReplayConfig(),  # noqa: B008 - frozen
    *,
    client: Client | None = None,
    cad_scene: str | Path | None = None,
    chunk_sweeps: int = CHUNK_SWEEPS,
    retries: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> list[SessionOutcome]:
    """Replay each (session, output folder) of ``jobs`` and return their outcomes in that
    order. With ``client``, every session is a task on its cluster, and when the batch has
    fewer sessions than the cluster has worker threads, a session of more than
    ``chunk_sweeps`` sweeps (0: none) is triangulated in chunks first; each task is retried
    ``retries`` times when it raises. Without, the sessions are replayed one after
    another here. ``progress`` is called with (done, total) sessions.

    Relative paths — sessions, output folders, ``cad_scene`` and the configuration's CAD
    scene — are made absolute here, and the outcomes hold them so; the workers must see the
    same files at the same paths (one machine, or a shared file system)."""
    # A worker may run in another folder or on another machine: give it paths that do not
    # depend on this process's working folder.
    jobs = [(Path(session).absolute(), Path(out).absolute()) for session, out in jobs]
    cad_scene = None if cad_scene is None else Path(cad_scene).absolute()
    if config.cad.scene is not None:
        scene = str(Path(config.cad.scene).absolute())
        config = replace(config, cad=replace(config.cad, scene=scene))
    outcomes: dict[int, SessionOutcome] = {}

    def settle(index: int, outcome: SessionOutcome) -> None:
        outcomes[index] = outcome
        if progress is not None:
            progress(len(outcomes), len(jobs))

    if client is None:
        for index, (session, out) in enumerate(jobs):
            run = partial(replay_session, session, out, config, cad_scene=cad_scene)
            settle(index, _caught(session, out, run))
        return [outcomes[index] for index in range(len(jobs))]

    from distributed import as_completed

    # Chunks spread a session over workers that would otherwise wait. With a session for
    # every worker thread none waits, and chunks only add the shipping of their points: four
    # copies of the Fig. 10 session on two workers ran 1.29x serial in chunks of 16 sweeps,
    # 1.48x whole.
    if len(jobs) >= sum(client.nthreads().values()):
        chunk_sweeps = 0
    pending: dict[Future, int] = {}
    for index, (session, out) in enumerate(jobs):
        chunks = _caught(session, out, partial(sweep_chunks, session, chunk_sweeps))
        if isinstance(chunks, SessionOutcome):
            settle(index, chunks)
            continue
        # A session of one chunk is triangulated in its own task: nothing to ship or merge.
        parts = (
            _submit_chunks(client, session, config.triangulation, chunks, retries)
            if len(chunks) > 1
            else []
        )
        future = client.submit(
            replay_session,
            session,
            out,
            config,
            cad_scene=cad_scene,
            chunks=parts,
            retries=retries,
            pure=False,
        )
        pending[future] = index
    for future in as_completed(pending):
        session, out = jobs[pending[future]]
        settle(pending[future], _caught(session, out, future.result))
    return [outcomes[index] for index in range(len(jobs))]


def replay_sessions(
    sessions: Sequence[str | Path],
    out: str | Path,
    config: ReplayConfig = ReplayConfig(),  # noqa: B008 - frozen
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    cad_scene: str | Path | None = None,
    chunk_sweeps: int = CHUNK_SWEEPS,
    retries: int = 0,
    progress: Callable[[int, int], None] | None = None,
    warn: Callable[[str], None] = lambda message: None,
) -> list[SessionOutcome]:
    """Replay ``sessions`` into ``out`` (:func:`output_folders`) as a batch: on the Dask
    scheduler at ``scheduler``, else on a local cluster of ``workers`` processes (see
    :func:`cluster_client`), else, without Dask installed, one after another here, which
    ``warn`` is told. ValueError for a ``scheduler`` without Dask, or two sessions of one name,
    before any work."""
    folders = output_folders(sessions, out)
    dask = have_dask()
    if not dask and scheduler is not None:
        raise ValueError(f"--scheduler needs Dask ({INSTALL_HINT})")
    if not dask:
        warn(
            "Dask is not installed, so the sessions are replayed one after another "
            f"({INSTALL_HINT} to spread them over cores or machines)"
        )
    with cluster_client(scheduler, workers) if dask else nullcontext() as client:
        return replay_batch(
            list(zip(sessions, folders, strict=True)),
            config,
            client=client,
            cad_scene=cad_scene,
            chunk_sweeps=chunk_sweeps,
            retries=retries,
            progress=progress,
        )


def outcome_table(outcomes: Sequence[SessionOutcome]) -> str:
    """The outcomes as an aligned text table, a row per session: its status, voxels,
    obstacles, the paper's modelling error at each node count and its time, or, for a
    session that failed, the error message."""
    nodes = sorted({n for outcome in outcomes for n, _ in outcome.errors_mm})
    rows = [
        ["session", "status", "voxels", "obstacles", *[f"error {n} nodes" for n in nodes], "time"]
    ]
    for outcome in outcomes:
        row = [str(outcome.session), outcome.status]
        if outcome.error is not None:
            rows.append([*row, outcome.error])
            continue
        errors = dict(outcome.errors_mm)
        shown = ["-" if errors.get(n) is None else f"{errors[n]:.2f} mm" for n in nodes]
        time_s = f"{outcome.seconds:.1f} s"
        rows.append([*row, str(outcome.voxels), str(outcome.obstacles), *shown, time_s])
    # A failed session's message is its row's last cell: the columns' widths leave it out.
    widths = [max(len(row[k]) for row in rows if k < len(row) - 1) for k in range(len(rows[0]) - 1)]
    return "\n".join(
        "  ".join([*(row[k].ljust(widths[k]) for k in range(len(row) - 1)), row[-1]])
        for row in rows
    )


def _submit_chunks(
    client: Client,
    session: str | Path,
    settings: TriangulationSettings,
    chunks: Sequence[tuple[int, ...]],
    retries: int,
) -> list[Future]:
    """One triangulation task per chunk of sweeps, in the chunks' order."""
    return [
        client.submit(
            triangulate_session, session, settings, sweeps=chunk, retries=retries, pure=False
        )
        for chunk in chunks
    ]


def _caught(session: str | Path, out: str | Path, run: Callable[[], T]) -> T | SessionOutcome:
    """``run()``, or the failed outcome of the session when it raises: whatever goes wrong
    with one session must not stop the batch."""
    try:
        return run()
    except Exception as error:
        return SessionOutcome.failed(session, out, error)


def _outcome(
    session: Path, out: Path, report: dict[str, Any], problems: tuple[str, ...], seconds: float
) -> SessionOutcome:
    models = report["models"]
    made = [model for model in models if "error" in model]
    largest = max(made, key=lambda model: model["n_nodes"], default=None)
    return SessionOutcome(
        session=session,
        out=out,
        voxels=report["stages"]["voxels"]["occupied"],
        obstacles=0 if largest is None else largest["n_clusters"],
        errors_mm=tuple(
            (
                model["requested_nodes"],
                model["error"]["paper_mean_mm"] if "error" in model else None,
            )
            for model in models
        ),
        problems=problems,
        seconds=seconds,
    )
