"""Batch replay on Dask distributed: many sessions and the chunks of a large one, on a
LocalCluster of two worker processes shared by the module, against serial replays."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from stripescan.cli import main
from stripescan.config.replay_config import ModelSettings, PictureSettings, ReplayConfig
from stripescan.config.scene import load_scene
from stripescan.simulator.record import simulate
from stripescan.workflows import batch_replay as batch
from stripescan.workflows.replay import replay
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SESSIONS
from tests.helpers.reports import without_times
from tests.helpers.simulated import short_scene

FIG10 = SESSIONS / "fig10"
NODES = (50, 100)
CONFIG = ReplayConfig(model=ModelSettings(nodes=NODES), pictures=PictureSettings("none"))
# (sweeps, seed) of the small sessions: different scans, so that no result can pass for another.
SMALL = {"north": (3, 5), "south": (2, 6), "east": (2, 7)}


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Three small simulated sessions, by name."""
    folder = tmp_path_factory.mktemp("sessions")
    made = {}
    for name, (sweeps, seed) in SMALL.items():
        (folder / f"{name}-scene").mkdir()
        scene = short_scene(folder / f"{name}-scene", sweeps=sweeps, seed=seed)
        simulate(load_scene(scene), folder / name)
        made[name] = folder / name
    return made


@pytest.fixture(scope="module")
def serial(sessions, tmp_path_factory):
    """Each small session's report as a serial replay writes it, times dropped."""
    out = tmp_path_factory.mktemp("serial")
    return {
        name: without_times(replay(path, out / name, CONFIG).report)
        for name, path in sessions.items()
    }


@pytest.fixture(scope="module")
def client():
    pytest.importorskip("distributed", reason="needs the cluster extra")
    with batch.cluster_client(workers=2) as client:
        yield client


def _report(folder):
    return without_times(yaml.safe_load((folder / "report.yaml").read_text()))


def test_a_batch_on_the_cluster_gives_each_session_its_serial_report(
    sessions, serial, client, tmp_path
):
    jobs = [(path, tmp_path / name) for name, path in sessions.items()]
    seen = []
    outcomes = batch.replay_batch(jobs, CONFIG, client=client, progress=lambda *a: seen.append(a))
    assert seen == [(1, 3), (2, 3), (3, 3)]
    for (name, path), outcome in zip(sessions.items(), outcomes, strict=True):
        assert (outcome.session, outcome.out, outcome.status) == (path, tmp_path / name, "ok")
        report = _report(tmp_path / name)
        assert report == serial[name]
        assert outcome.voxels == report["stages"]["voxels"]["occupied"]
        errors = [(m["requested_nodes"], m["error"]["paper_mean_mm"]) for m in report["models"]]
        assert list(outcome.errors_mm) == errors
        assert outcome.obstacles == report["models"][-1]["n_clusters"] > 0


def test_a_chunked_session_gives_the_serial_grid_and_points(client, tmp_path):
    chunks = batch.sweep_chunks(FIG10, 5)
    assert [len(chunk) for chunk in chunks] == [5, 5, 5, 5, 3]
    chunked = batch.triangulate_in_chunks(client, FIG10, chunk_sweeps=5)
    alone = triangulate_session(FIG10)
    one, other = alone.grid.voxels(), chunked.grid.voxels()
    np.testing.assert_array_equal(other.ijk, one.ijk)
    np.testing.assert_array_equal(other.hits, one.hits)
    np.testing.assert_allclose(other.centroid_mm, one.centroid_mm, rtol=0, atol=1e-9)
    for name in ("points_mm", "camera", "laser", "sweep", "seq", "line", "centre_px"):
        np.testing.assert_array_equal(getattr(chunked.points, name), getattr(alone.points, name))
    assert chunked.rejected == alone.rejected
    assert (chunked.frames, chunked.confirmed, chunked.seen_once, chunked.gaps) == (
        alone.frames,
        alone.confirmed,
        alone.seen_once,
        alone.gaps,
    )
    # and the replay of a chunked session models the merged grid
    (outcome,) = batch.replay_batch(
        [(FIG10, tmp_path / "fig10")], CONFIG, client=client, chunk_sweeps=5
    )
    stages = _report(tmp_path / "fig10")["stages"]
    assert outcome.status == "ok" and outcome.voxels == len(one) == stages["voxels"]["occupied"]
    assert stages["triangulation"]["points"] == len(alone.points)


def test_a_session_is_chunked_only_while_workers_would_wait(sessions, client, tmp_path):
    """Two sessions of 2 and 3 sweeps with chunks of 1 sweep on 2 workers: a session per
    worker, so each is triangulated whole in its replay; alone, a session is chunked."""
    from distributed import get_task_stream

    def triangulations(jobs: list) -> int:
        with get_task_stream(client) as stream:
            outcomes = batch.replay_batch(jobs, CONFIG, client=client, chunk_sweeps=1)
        assert [outcome.status for outcome in outcomes] == ["ok"] * len(jobs)
        return sum(task["key"].startswith("triangulate_session") for task in stream.data)

    pair = [(sessions[name], tmp_path / "pair" / name) for name in ("north", "south")]
    assert triangulations(pair) == 0
    assert triangulations([(sessions["north"], tmp_path / "alone")]) == SMALL["north"][0]


def test_sweeps_outside_the_session_are_refused():
    with pytest.raises(ValueError, match=r"no sweeps \[99\]"):
        triangulate_session(FIG10, sweeps=[0, 99])


def test_a_failing_session_fails_alone_and_the_command_exits_1(
    sessions, serial, client, tmp_path, capsys
):
    broken = tmp_path / "broken"
    shutil.copytree(sessions["south"], broken)
    (broken / "calibration" / "rig.yaml").unlink()
    config = tmp_path / "replay.yaml"
    config.write_text("pictures: {renderer: none}\n")
    out = tmp_path / "out"
    args = [sessions["north"], broken, sessions["east"], "--out", out, "--config", config]
    args += ["--nodes", "50,100", "--scheduler", client.scheduler.address, "--retries", "1"]
    assert main(["replay", *map(str, args)]) == 1
    printed = capsys.readouterr()
    rows = {line.split()[0]: line for line in printed.out.splitlines()}
    assert set(rows) == {"session", str(sessions["north"]), str(broken), str(sessions["east"])}
    assert rows[str(broken)].split()[1] == "failed" and "rig.yaml" in rows[str(broken)]
    assert f"{broken} failed: FileNotFoundError" in printed.err
    assert _report(out / "north") == serial["north"] and _report(out / "east") == serial["east"]
    assert not (out / "broken").exists()


def test_without_dask_several_sessions_are_replayed_one_after_another(
    sessions, serial, tmp_path, capsys, monkeypatch
):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    assert not batch.have_dask()
    config = tmp_path / "replay.yaml"
    config.write_text("pictures: {renderer: none}\n")
    two = [str(sessions["north"]), str(sessions["south"])]
    args = [*two, "--out", str(tmp_path), "--config", str(config), "--nodes", "50,100"]
    assert main(["replay", *args]) == 0
    printed = capsys.readouterr()
    assert "one after another" in printed.err and batch.INSTALL_HINT in printed.err
    assert {line.split()[1] for line in printed.out.splitlines()[1:]} == {"ok"}
    assert _report(tmp_path / "north") == serial["north"]
    assert _report(tmp_path / "south") == serial["south"]
    assert main(["replay", two[0], "--out", str(tmp_path / "x"), "--scheduler", "tcp://a:1"]) == 2
    assert "--scheduler needs Dask" in capsys.readouterr().err


def test_sessions_of_one_name_are_refused_before_any_work(sessions, tmp_path):
    assert batch.output_folders([sessions["north"]], tmp_path) == [tmp_path]
    with pytest.raises(ValueError, match="more than one session is named north"):
        batch.output_folders([sessions["north"], sessions["south"], sessions["north"]], tmp_path)


def test_a_worker_killed_mid_batch_is_survived(sessions, serial, client, tmp_path):
    # Every session twice, into two folders: enough tasks that some are running at the kill.
    jobs = [(path, tmp_path / run / name) for run in "ab" for name, path in sessions.items()]
    killed = []

    def kill_a_busy_worker(done: int, total: int) -> None:
        busy = [worker for worker, keys in client.processing().items() if keys]
        if not killed and busy:
            pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    outcomes = batch.replay_batch(
        jobs, CONFIG, client=client, retries=2, progress=kill_a_busy_worker
    )
    assert killed
    assert [outcome.status for outcome in outcomes] == ["ok"] * len(jobs)
    for _, out in jobs:
        assert _report(out) == serial[out.name]
    client.wait_for_workers(2, timeout=60)  # the nanny starts the killed worker again


def _ready() -> tuple[bool, int, bool, tuple[int, ...]]:
    """On a worker: the replay's modules imported, OpenCV's threads, Dask's profiler on or
    glibc told to trim freed memory at once, the cores it may run on."""
    import cv2
    import dask

    enabled = dask.config.get("distributed.worker.profile.enabled") or (
        "MALLOC_TRIM_THRESHOLD_" in os.environ
    )
    cores = tuple(sorted(os.sched_getaffinity(0)))
    return "stripescan.workflows.replay" in sys.modules, cv2.getNumThreads(), enabled, cores


def test_every_worker_is_made_ready_to_replay_as_it_joins(client):
    """The warm-up runs on each worker as it joins, the one the nanny started again after
    the kill above too; the profiler that would sample every task is off and glibc keeps its
    default trimming; each worker keeps to a core of its own."""
    client.wait_for_workers(2, timeout=60)
    ready = client.run(_ready)
    assert {state[:3] for state in ready.values()} == {(True, 1, False)}
    # The cores of the worker's event loop and of the thread its tasks run in.
    tasks = {w: client.submit(_ready, workers=[w], pure=False).result()[3] for w in ready}
    cores = [state[3] for state in ready.values()]
    mine = sorted(os.sched_getaffinity(0))
    assert all(len(core) == 1 and core[0] in mine for core in cores), cores
    assert len(set(cores)) == min(2, len(mine)), cores
    assert tasks == {w: state[3] for w, state in ready.items()}


def test_the_local_cluster_listens_on_loopback_only(client):
    """Whoever reaches a scheduler can run code on its workers."""
    addresses = [client.scheduler.address, *client.scheduler_info()["workers"]]
    assert addresses and all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses


def test_a_batch_leaves_no_process_behind(sessions, tmp_path):
    """The command in its own process group: when it has exited, the group is empty (the
    workers, their render workers and multiprocessing's resource tracker all reaped)."""
    pytest.importorskip("distributed", reason="needs the cluster extra")
    config = tmp_path / "replay.yaml"
    config.write_text("pictures: {renderer: none}\n")
    command = [sys.executable, "-m", "stripescan.cli", "replay", str(sessions["south"]),
               str(sessions["east"]), "--out", str(tmp_path / "out"), "--config", str(config),
               "--nodes", "50", "--workers", "2", "--quiet"]  # fmt: skip
    batch_run = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, start_new_session=True)
    _, err = batch_run.communicate(timeout=300)
    assert batch_run.returncode == 0, err
    # The command led its own group: the group's id is its pid.
    group = subprocess.run(["ps", "-o", "pid=,stat=,args=", "-g", str(batch_run.pid)],
                           capture_output=True, text=True).stdout  # fmt: skip
    assert group.strip() == "", group
