"""The replay of the bundled Fig. 10 session as a user runs it: ``stripescan replay`` as a
whole process, pictures included, warm (numba's compiled kernels cached, as the install's
warm-up leaves them) and cold (an empty kernel cache).

Warm: the median of runs of the wall time of the whole process beside the sum of its computing
stages (the triangulation, the CAD, density and GNG stages, the free space and the output
files, as report.yaml times them), their ratio (what starting Python, importing the libraries,
the pictures beyond what is drawn beside the computing, and ending cost), each stage's time,
the pictures drawn by Open3D, and the peak memory (resident set) of the process. Cold: one run
with numba's cache in an empty folder, so that every kernel is compiled."""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from benchmarks.figures import Figure
from tests.conftest import ROOT, SESSIONS

RUNS = 5
COMPUTING = ("triangulation", "cad", "density", "gng", "free_space", "output")
FIG10 = SESSIONS / "fig10"


def replay_process(
    session: Path, out: Path, *options: str, env: dict[str, str] | None = None
) -> tuple[float, dict]:
    """The wall time (s) of one ``stripescan replay`` process of ``session`` into ``out``,
    with the command's ``options``, and its report."""
    started = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "stripescan",
            "replay",
            str(session),
            "--out",
            str(out),
            "--quiet",
            *options,
        ],  # fmt: skip
        cwd=ROOT,
        env=dict(os.environ) if env is None else env,
        check=True,
        capture_output=True,
    )
    seconds = time.perf_counter() - started
    return seconds, yaml.safe_load((out / "report.yaml").read_text())


def run() -> list[Figure]:
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as folder:
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        runs = [replay_process(FIG10, Path(folder) / f"warm-{k}", env=env) for k in range(RUNS)]
        peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        cache = Path(folder) / "numba-cache"
        cold_env = {**env, "NUMBA_CACHE_DIR": str(cache)}
        cold, _ = replay_process(FIG10, Path(folder) / "cold", env=cold_env)
    stages = [
        {name: stage["seconds"] for name, stage in report["stages"].items() if "seconds" in stage}
        for _, report in runs
    ]
    total = statistics.median(seconds for seconds, _ in runs)
    computing = statistics.median(sum(s[name] for name in COMPUTING) for s in stages)
    figures = [
        Figure("replay_fig10_total", total, "s"),
        Figure("replay_fig10_computing_stages", computing, "s"),
        Figure("replay_fig10_total_over_computing", total / computing, "x"),
        Figure("replay_fig10_cold_total", cold, "s", baseline=total),
    ]
    figures += [
        Figure(f"replay_fig10_{name}", statistics.median(s[name] for s in stages), "s")
        for name in stages[0]
    ]
    pictures = runs[0][1]["pictures"]
    drawn_by_open3d = sum(renderer == "open3d" for renderer in pictures.values())
    figures.append(Figure("replay_fig10_pictures_by_open3d", float(drawn_by_open3d), "pictures"))
    # ru_maxrss of children is the largest of any child so far: ours, unless an earlier one
    # (the MDP environment's, say) was larger, which `before` shows.
    if peak_kib > before:
        figures.append(Figure("replay_fig10_peak_memory", peak_kib / 1024, "MiB"))
    return figures
