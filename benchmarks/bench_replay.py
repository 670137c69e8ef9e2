"""The replay of the bundled Fig. 10 session end to end, as `stripescan replay` runs it: the
wall time of each stage and the whole, and the peak memory (resident set) of the process.

It runs in a child process so that its peak memory is its own, not the benchmark suite's."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.figures import Figure
from tests.conftest import SESSIONS

NODES = "50,100,150,200,250"
_CHILD = """
import json, sys, time
from stripescan.workflows.replay import replay
from stripescan.config.replay_config import ModelSettings, ReplayConfig
config = ReplayConfig(model=ModelSettings(nodes=tuple(int(n) for n in sys.argv[3].split(","))))
started = time.perf_counter()
report = replay(sys.argv[1], sys.argv[2], config).report
stages = {name: stage["seconds"] for name, stage in report["stages"].items() if "seconds" in stage}
print(json.dumps({"total": time.perf_counter() - started, "stages": stages,
                  "pictures": report["pictures"]}))
"""


def run() -> list[Figure]:
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "replay"
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        done = subprocess.run(
            [sys.executable, "-c", _CHILD, str(SESSIONS / "fig10"), str(out), NODES],
            capture_output=True,
            text=True,
            check=True,
        )
        peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    result = json.loads(done.stdout.strip().splitlines()[-1])
    figures = [Figure("replay_fig10_total", result["total"], "s")]
    figures += [
        Figure(f"replay_fig10_{stage}", seconds, "s") for stage, seconds in result["stages"].items()
    ]
    drawn_by_open3d = sum(renderer == "open3d" for renderer in result["pictures"].values())
    figures.append(Figure("replay_fig10_pictures_by_open3d", float(drawn_by_open3d), "pictures"))
    # ru_maxrss of children is the largest of any child so far: ours, unless an earlier one
    # (the MDP environment's, say) was larger, which `before` shows.
    if peak_kib > before:
        figures.append(Figure("replay_fig10_peak_memory", peak_kib / 1024, "MiB"))
    return figures
