"""MDP's ``GrowingNeuralGasNode`` in an environment of its own, timed for benchmarks/bench_gng.py.

MDP (Modular toolkit for Data Processing, PyPI name "MDP") needs numpy < 1.24, older than this
project's, so it runs in a venv of its own, build/mdp-venv, made with pip from PyPI the first
time it is needed and reused afterwards. A subprocess of that venv runs this very file as a
script on arrays passed in .npy files; that part imports nothing but the standard library,
numpy and mdp.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

VENV = Path(__file__).resolve().parents[1] / "build" / "mdp-venv"
REQUIREMENTS = ("numpy<1.24", "MDP")
_READY = VENV / "ready.txt"  # written last, so a half-made venv is never taken for a made one
_SETUP_TIMEOUT_S = 600
_RUN_TIMEOUT_S = 600


class MdpUnavailable(RuntimeError):
    """MDP's venv could not be made or its run failed; the message says why."""


def _run(command: list[str], timeout_s: float) -> None:
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as error:
        raise MdpUnavailable(f"{' '.join(command)}: {error}") from error
    if done.returncode != 0:
        output = (done.stderr.strip() or done.stdout.strip()).splitlines()
        raise MdpUnavailable(f"{' '.join(command)} exited {done.returncode}: {output[-1:]}")


def mdp_python() -> Path:
    """The interpreter of MDP's venv, making the venv first if it is not there yet."""
    python = VENV / "bin" / "python"
    if _READY.exists():
        return python
    shutil.rmtree(VENV, ignore_errors=True)
    try:
        _run([sys.executable, "-m", "venv", str(VENV)], _SETUP_TIMEOUT_S)
        # Few retries and a short timeout, so that without a network this fails in seconds.
        install = ["-m", "pip", "install", "--quiet", "--retries", "1", "--timeout", "20"]
        _run([str(python), *install, *REQUIREMENTS], _SETUP_TIMEOUT_S)
    except MdpUnavailable:
        shutil.rmtree(VENV, ignore_errors=True)
        raise
    _READY.write_text(" ".join(REQUIREMENTS) + "\n")
    return python


def time_mdp(
    points: np.ndarray,
    start: np.ndarray,
    grow: np.ndarray,
    timed: np.ndarray,
    parameters: dict[str, float],
) -> tuple[float, int]:
    """Time MDP's GNG: start at ``points[start]``, train on ``points[grow]``, then time training
    on ``points[timed[k]]`` for each row k in turn.

    ``points`` (N, D) mm; ``start`` (2,), ``grow`` (G,) and ``timed`` (passes, M) point
    indices; ``parameters`` the keyword arguments of ``GrowingNeuralGasNode``. Returns the
    median pass in signals per second and the node count at the end.
    """
    python = mdp_python()
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        np.save(work / "points.npy", points)
        np.save(work / "start.npy", start)
        np.save(work / "grow.npy", grow)
        np.save(work / "timed.npy", timed)
        (work / "parameters.json").write_text(json.dumps(parameters))
        _run([str(python), str(Path(__file__).resolve()), str(work)], _RUN_TIMEOUT_S)
        result = json.loads((work / "result.json").read_text())
    return result["signals_per_s"], result["nodes"]


def _train(work: Path) -> None:
    """In MDP's venv: train as :func:`time_mdp` describes and write result.json to ``work``."""
    import mdp  # only MDP's venv has it

    points = np.load(work / "points.npy")
    # Copies: MDP moves its nodes in place, and must not move the points.
    start = [points[i].copy() for i in np.load(work / "start.npy")]
    parameters = json.loads((work / "parameters.json").read_text())
    node = mdp.nodes.GrowingNeuralGasNode(start_poss=start, **parameters)
    node.train(points[np.load(work / "grow.npy")])
    rates = []
    for indices in np.load(work / "timed.npy"):
        signals = points[indices]
        started = time.perf_counter()
        node.train(signals)
        rates.append(len(signals) / (time.perf_counter() - started))
    result = {"signals_per_s": float(np.median(rates)), "nodes": len(node.graph.nodes)}
    (work / "result.json").write_text(json.dumps(result))


if __name__ == "__main__":
    _train(Path(sys.argv[1]))
