"""MDP's ``GrowingNeuralGasNode`` in an environment of its own, timed for benchmarks/bench_gng.py.

MDP (Modular toolkit for Data Processing, PyPI name "MDP") needs numpy < 1.24, older than this
project's, so it runs in a venv of its own, build/mdp-venv, made with pip from PyPI the first
time it is needed and reused afterwards. A subprocess of that venv runs this very file as a
script on arrays passed in .npy files, timing a pass whenever it is asked; that part imports
nothing but the standard library, numpy and mdp.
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


class MdpGng:
    """MDP's GNG in a process of its own, timed pass by pass, so that its passes can take
    turns with another's on the same machine state. Started on ``points[start]`` and trained
    on ``points[grow]``; :meth:`time_pass` k then times training on ``points[timed[k]]``.

    ``points`` (N, D) mm; ``start`` (2,), ``grow`` (G,) and ``timed`` (passes, M) point
    indices; ``parameters`` the keyword arguments of ``GrowingNeuralGasNode``. Use as a
    context manager.
    """

    def __init__(
        self,
        points: np.ndarray,
        start: np.ndarray,
        grow: np.ndarray,
        timed: np.ndarray,
        parameters: dict[str, float],
    ) -> None:
        python = mdp_python()
        self._folder = tempfile.TemporaryDirectory()
        work = Path(self._folder.name)
        np.save(work / "points.npy", points)
        np.save(work / "start.npy", start)
        np.save(work / "grow.npy", grow)
        np.save(work / "timed.npy", timed)
        (work / "parameters.json").write_text(json.dumps(parameters))
        self._process = subprocess.Popen(
            [str(python), str(Path(__file__).resolve()), str(work)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.nodes = int(self._answer())  # once grown

    def __enter__(self) -> MdpGng:
        return self

    def __exit__(self, *_: object) -> None:
        self._process.stdin.close()
        try:
            self._process.wait(timeout=_RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        self._process.stdout.close()
        self._process.stderr.close()
        self._folder.cleanup()

    def time_pass(self, k: int) -> float:
        """Signals per second of MDP's training on row ``k`` of ``timed``."""
        self._process.stdin.write(f"{k}\n")
        self._process.stdin.flush()
        return float(self._answer())

    def _answer(self) -> str:
        line = self._process.stdout.readline()
        if not line:
            said = self._process.stderr.read().strip().splitlines()
            raise MdpUnavailable(f"MDP's process ended: {said[-1:]}")
        return line


def _serve(work: Path) -> None:
    """In MDP's venv: grow as :class:`MdpGng` describes, print the node count, then for each
    pass number read from stdin, train on that pass's signals and print signals per second."""
    import mdp  # only MDP's venv has it

    points = np.load(work / "points.npy")
    # Copies: MDP moves its nodes in place, and must not move the points.
    start = [points[i].copy() for i in np.load(work / "start.npy")]
    parameters = json.loads((work / "parameters.json").read_text())
    node = mdp.nodes.GrowingNeuralGasNode(start_poss=start, **parameters)
    node.train(points[np.load(work / "grow.npy")])
    timed = np.load(work / "timed.npy")
    print(len(node.graph.nodes), flush=True)
    for line in sys.stdin:
        signals = points[timed[int(line)]]
        started = time.perf_counter()
        node.train(signals)
        print(len(signals) / (time.perf_counter() - started), flush=True)


if __name__ == "__main__":
    _serve(Path(sys.argv[1]))
