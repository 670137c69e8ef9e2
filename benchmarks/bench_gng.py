"""Growing Neural Gas speed in signals per second of :class:`GrowingNeuralGas` (draws included),
on 50,000 points on three faces of a 300 mm cube: a surface, like the voxels GNG models.

The loop runs on one thread, so every figure is one core's; each is the median of five passes.

- ``gng_signals_per_s_250_nodes``: a graph grown with the default parameters to 250 nodes, the
  paper's largest count, with the default ``neighbour_search="auto"``.
- Scaling: graphs grown to 100-20,000 nodes with the default parameters (λ = 600, and as
  many signals again to settle), then timed on the same graph with the brute scan
  (``gng_brute_...``) and with the grid (``gng_grid_...``).
- ``gng_grid_break_even_nodes``: where the grid overtakes the scan, interpolated linearly in
  time per signal between the two node counts around it; ``GRID_FROM_NODES`` in
  modeling/gng.py comes from it.
- MDP: ``mdp.nodes.GrowingNeuralGasNode`` (pure Python, in its own venv: benchmarks/mdp_env.py)
  on the same points with the same parameters, grown from two of the points to 250 nodes
  (λ = 20: at its speed λ = 600 would take minutes, and λ only matters while a graph grows)
  and then timed pass by pass, each of its passes after one of ours, so that both see the
  same machine; beside ours and as the ratio of the two medians. Its signals are drawn
  uniformly from the points here. Its GNG differs in details that barely change its cost: it
  adds the distance, not its square, to the error, and gives an inserted node the mean error
  of its two parents.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from benchmarks import mdp_env
from benchmarks.figures import Figure
from stripescan.modeling.gng import GrowingNeuralGas

PAPER_NODES = 250  # the paper's largest node count: the headline and the MDP comparison
HEADLINE_SIGNALS = 400_000  # per pass
NODE_COUNTS = (100, 200, 250, 300, 500, 1000, 5000, 20_000)
MDP_GROW_LAMBDA = 20  # MDP grows at a thousand signals a second: λ = 600 would take minutes
GRID_SIGNALS = 100_000  # per pass
# Short passes and the median of several, so a pass another process slows is not the figure.
PASSES = 5
MDP_SIGNALS = 1_000  # per pass: MDP does about a thousand signals per second at 250 nodes


def _surface_points() -> np.ndarray:
    """(50,000, 3) mm uniform on the three faces of a 300 mm cube that meet at the origin."""
    rng = np.random.default_rng(0)
    points = rng.uniform(0.0, 300.0, size=(50_000, 3))
    points[np.arange(len(points)), rng.integers(0, 3, len(points))] = 0.0
    return points


def _one_pass(gng: GrowingNeuralGas, points: np.ndarray, signals: int) -> float:
    """Signals per second of ``signals`` more signals on the fitted ``gng``."""
    started = time.perf_counter()
    gng.partial_fit(points, n_signals=signals)
    return signals / (time.perf_counter() - started)


def _signals_per_s(gng: GrowingNeuralGas, points: np.ndarray, signals: int) -> float:
    """The median of the passes of ``signals`` more signals on the fitted ``gng``."""
    gng.partial_fit(points, n_signals=1_000)  # compiled and cached before timing
    return statistics.median(_one_pass(gng, points, signals) for _ in range(PASSES))


def _brute_signals(nodes: int) -> int:
    """Signals per brute pass: the scan's time grows with the node count, keep a pass short."""
    return max(5_000, min(GRID_SIGNALS, 50_000_000 // nodes))


def _scaling(points: np.ndarray) -> list[Figure]:
    figures = []
    rates = []
    for nodes in NODE_COUNTS:
        gng = GrowingNeuralGas(nodes, random_state=0).fit(points)
        rate = {}
        for search, signals in (("brute", _brute_signals(nodes)), ("grid", GRID_SIGNALS)):
            gng.neighbour_search = search
            rate[search] = _signals_per_s(gng, points, signals)
            figures.append(
                Figure(f"gng_{search}_signals_per_s_{nodes}_nodes", rate[search], "signals/s")
            )
        rates.append((nodes, rate["brute"], rate["grid"]))
    break_even = _break_even(rates)
    if break_even is None:
        print("gng: the grid never overtook the brute scan", file=sys.stderr)
    else:
        figures.append(Figure("gng_grid_break_even_nodes", break_even, "nodes"))
    return figures


def _break_even(rates: list[tuple[int, float, float]]) -> float | None:
    """Node count where the grid's time per signal falls to the scan's, from (nodes, brute
    signals/s, grid signals/s) rows in increasing node count; None if it never does."""
    gain = [(nodes, 1.0 / brute - 1.0 / grid) for nodes, brute, grid in rates]
    if gain[0][1] >= 0.0:
        return float(gain[0][0])
    for (n0, g0), (n1, g1) in zip(gain, gain[1:], strict=False):
        if g1 >= 0.0:
            return n0 + (n1 - n0) * -g0 / (g1 - g0)
    return None


def _headline(points: np.ndarray) -> list[Figure]:
    """Ours at ``PAPER_NODES`` nodes and MDP's on the same points and parameters, their
    passes taking turns, and ours over MDP's."""
    gng = GrowingNeuralGas(max_nodes=PAPER_NODES, random_state=0).fit(points)
    gng.partial_fit(points, n_signals=1_000)  # compiled and cached before timing
    parameters = {
        "eps_b": gng.epsilon_b,
        "eps_n": gng.epsilon_n,
        "max_age": gng.age_max,
        "lambda_": MDP_GROW_LAMBDA,
        "alpha": gng.alpha,
        "d": 1.0 - gng.beta,  # MDP multiplies the errors by d after every signal
        "max_nodes": PAPER_NODES,
    }
    rng = np.random.default_rng(1)
    start = rng.choice(len(points), size=2, replace=False)
    grow = rng.integers(0, len(points), MDP_GROW_LAMBDA * PAPER_NODES)
    timed = rng.integers(0, len(points), (PASSES, MDP_SIGNALS))
    ours, theirs = [], []
    try:
        with mdp_env.MdpGng(points, start, grow, timed, parameters) as mdp:
            if mdp.nodes != PAPER_NODES:
                print(f"gng: MDP grew {mdp.nodes} nodes, not {PAPER_NODES}", file=sys.stderr)
            for k in range(PASSES):
                ours.append(_one_pass(gng, points, HEADLINE_SIGNALS))
                theirs.append(mdp.time_pass(k))
    except mdp_env.MdpUnavailable as error:
        print(f"gng: no MDP comparison, MDP's environment is unavailable: {error}", file=sys.stderr)
        ours += [_one_pass(gng, points, HEADLINE_SIGNALS) for _ in range(PASSES - len(ours))]
    headline = statistics.median(ours)
    figures = [Figure(f"gng_signals_per_s_{PAPER_NODES}_nodes", headline, "signals/s")]
    if len(theirs) == PASSES:
        mdp_rate = statistics.median(theirs)
        figures += [
            Figure(f"gng_mdp_signals_per_s_{PAPER_NODES}_nodes", mdp_rate, "signals/s"),
            Figure(f"gng_speedup_over_mdp_{PAPER_NODES}_nodes", headline / mdp_rate, "x"),
        ]
    return figures


def run() -> list[Figure]:
    points = _surface_points()
    return [*_headline(points), *_scaling(points)]


if __name__ == "__main__":
    for figure in run():
        print(figure.line())
