"""Growing Neural Gas (Fritzke) as a scikit-learn-shaped estimator.

The algorithm follows the paper's section 3.1, steps i–xi (Fritzke's GNG):

i.    start with two nodes at two distinct input points drawn by ``sample_weight``;
ii.   draw a signal ξ from the input points with probability ∝ ``sample_weight``;
iii.  find the nearest node s1 and the second nearest s2 by *Euclidean* distance. The paper's
      eq. 3 writes a dot product, which ranks nodes by projection rather than by distance and
      does not find the nearest node of unnormalised 3D points, so it is not used here;
iv.   age every edge from s1 by 1;
v.    add ‖ξ − w_s1‖² (mm²) to s1's error;
vi.   move s1 by ε_b (ξ − w_s1) and each topological neighbour n of s1 by ε_n (ξ − w_n);
vii.  set the age of edge s1–s2 to 0, creating it if absent;
viii. remove the edges from s1 older than ``age_max`` (age > age_max), then the nodes left
      without edges (only edges from s1 ever age, so only s1's neighbours can lose their last
      edge);
ix.   after every λ-th signal (counted since the last ``fit``), while fewer than
      ``max_nodes`` nodes exist: take the node q of largest error and its neighbour f of
      largest error, insert r at (w_q + w_f) / 2, replace edge q–f by q–r and r–f (age 0), then
      E_q ← α E_q, E_f ← α E_f and E_r ← E_q (the new, already decreased value) — Fritzke's form;
x.    after every signal (and after any insertion), decrease every error: E ← E − β E;
xi.   ``fit`` runs exactly ``n_signals`` signals; growth stops once ``max_nodes`` nodes exist and
      the remaining signals only adapt positions and edges.

Plain GNG has no utility criterion (GNG-U): a node that never wins keeps the edges it has to
other never-winning nodes, since only a winner's edges age. Nodes inserted in the gap between
two separated clusters before the edge across it aged out stay there as a small stranded
component; ``predict`` on the input points tells the nodes that win from those that do not.

Random numbers are drawn with numpy (two start indices, then all signal indices up front), and
the per-signal loop in :func:`_run_signals` is compiled with numba, so one seed gives the same
graph bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

# Signal indices are drawn in chunks so that very long runs do not hold all draws in memory;
# the chunk size is fixed so the draws, and hence the graph, depend only on the seed.
_DRAW_CHUNK = 1 << 20


@njit(cache=True)
def _run_signals(
    points: np.ndarray,
    signals: np.ndarray,
    w: np.ndarray,
    err: np.ndarray,
    age: np.ndarray,
    deg: np.ndarray,
    active: np.ndarray,
    n_seen: int,
    lambda_: int,
    epsilon_b: float,
    epsilon_n: float,
    age_max: int,
    alpha: float,
    beta: float,
    lazy: bool,
) -> int:
    """Apply the signals ``points[signals]`` to the graph state in place; return the new count.

    With ``lazy`` the decay E <- E - beta E of step x is kept as one common factor instead of
    being applied to every node after every signal (Fišer, Faigl & Kulich 2013): ``err`` then
    holds E / scale while the loop runs, which orders the nodes the same way, and is turned
    back into E at the end. The same arithmetic up to rounding, and no pass over all nodes.

    State, all with capacity ``cap`` = max_nodes: ``w`` (cap, D) node positions (mm), ``err``
    (cap,) accumulated squared errors (mm²), ``age`` (cap, cap) int32 symmetric edge ages with -1
    for no edge, ``deg`` (cap,) number of edges per node, ``active`` (cap,) whether a slot holds
    a node. Free slots are reused lowest first, which keeps the run deterministic.
    """
    cap = w.shape[0]
    dim = w.shape[1]
    n_active = 0
    for i in range(cap):
        if active[i]:
            n_active += 1
    scale = 1.0
    for t in range(signals.shape[0]):
        xi = points[signals[t]]
        # iii: nearest and second nearest by squared Euclidean distance (ties: lowest slot).
        s1 = -1
        s2 = -1
        d1 = np.inf
        d2 = np.inf
        for i in range(cap):
            if not active[i]:
                continue
            d = 0.0
            for k in range(dim):
                diff = xi[k] - w[i, k]
                d += diff * diff
            if d < d1:
                s2 = s1
                d2 = d1
                s1 = i
                d1 = d
            elif d < d2:
                s2 = i
                d2 = d
        # iv, vi and viii in one pass over s1's row: only s1's edges age, so only they can
        # pass age_max; the edge to s2 is reset by vii and never removed.
        for j in range(cap):
            if age[s1, j] >= 0:
                for k in range(dim):
                    w[j, k] += epsilon_n * (xi[k] - w[j, k])
                grown = age[s1, j] + 1
                if grown > age_max and j != s2:
                    age[s1, j] = -1
                    age[j, s1] = -1
                    deg[s1] -= 1
                    deg[j] -= 1
                    if deg[j] == 0:
                        active[j] = False
                        err[j] = 0.0
                        n_active -= 1
                else:
                    age[s1, j] = grown
                    age[j, s1] = grown
        # v: error before moving s1.
        err[s1] += d1 / scale
        for k in range(dim):
            w[s1, k] += epsilon_b * (xi[k] - w[s1, k])
        # vii
        if age[s1, s2] < 0:
            deg[s1] += 1
            deg[s2] += 1
        age[s1, s2] = 0
        age[s2, s1] = 0
        n_seen += 1
        # ix
        if n_seen % lambda_ == 0 and n_active < cap:
            q = -1
            for i in range(cap):
                if active[i] and (q < 0 or err[i] > err[q]):
                    q = i
            f = -1
            for j in range(cap):
                if age[q, j] >= 0 and (f < 0 or err[j] > err[f]):
                    f = j
            # A node without edges (only possible in a hand-made start state) cannot be split.
            if f >= 0:
                _insert(w, err, age, deg, active, q, f, alpha)
                n_active += 1
        # x
        if lazy:
            scale -= beta * scale
            if scale < 1e-150:  # fold the factor in before it underflows
                for i in range(cap):
                    err[i] *= scale
                scale = 1.0
        else:
            for i in range(cap):
                err[i] -= beta * err[i]
    for i in range(cap):
        err[i] *= scale
    return n_seen


@njit(cache=True)
def _insert(
    w: np.ndarray,
    err: np.ndarray,
    age: np.ndarray,
    deg: np.ndarray,
    active: np.ndarray,
    q: int,
    f: int,
    alpha: float,
) -> int:
    """Step ix: put a node halfway along edge q–f in the lowest free slot; return that slot."""
    r = 0
    while active[r]:
        r += 1
    for k in range(w.shape[1]):
        w[r, k] = 0.5 * (w[q, k] + w[f, k])
    # Edge q–f is replaced by q–r and r–f, so the degrees of q and f are unchanged.
    age[q, f] = -1
    age[f, q] = -1
    age[q, r] = 0
    age[r, q] = 0
    age[r, f] = 0
    age[f, r] = 0
    deg[r] = 2
    active[r] = True
    err[q] *= alpha
    err[f] *= alpha
    err[r] = err[q]
    return r


class GrowingNeuralGas:
    """Growing Neural Gas network fitted to points (N, D), usually D = 3 in mm.

    Parameters
    ----------
    max_nodes:
        Largest number of nodes; insertion stops when it is reached.
    n_signals:
        Signals applied by :meth:`fit`. ``None`` means ``2 * lambda_ * max_nodes``: growing from 2
        to ``max_nodes`` nodes takes ``(max_nodes - 2) * lambda_`` signals, so at least as many
        again are left to settle the graph.
    lambda_:
        Signals between node insertions.
    epsilon_b, epsilon_n:
        Fractions of the way to the signal by which the winner and its neighbours move.
    age_max:
        Edges older than this (in winning signals of an end node) are removed.
    alpha:
        Factor on the errors of q and f at an insertion.
    beta:
        Fraction of every error removed after each signal.
    error_decay:
        ``"lazy"`` (default) keeps that decay as one common factor, exactly as the paper's
        E <- E - beta E up to rounding; ``"eager"`` applies it to every node after every signal.
    random_state:
        Seed of the numpy generator for the start nodes and the signal draws.

    Attributes (after fitting)
    --------------------------
    nodes_: (K, D) float64 node positions (mm).
    edges_: (E, 2) int64 node index pairs, i < j, sorted lexicographically.
    edge_ages_: (E,) int64 age of each edge of ``edges_``.
    errors_: (K,) float64 accumulated squared error per node (mm²).
    n_signals_seen_: signals applied since the last :meth:`fit`.

    These attributes are the whole learned state: :meth:`partial_fit` continues from them.
    """

    def __init__(
        self,
        max_nodes: int = 250,
        *,
        n_signals: int | None = None,
        lambda_: int = 600,
        epsilon_b: float = 0.05,
        epsilon_n: float = 0.0006,
        age_max: int = 88,
        alpha: float = 0.5,
        beta: float = 0.0005,
        error_decay: str = "lazy",
        random_state: int | None = None,
    ) -> None:
        self.max_nodes = max_nodes
        self.n_signals = n_signals
        self.lambda_ = lambda_
        self.epsilon_b = epsilon_b
        self.epsilon_n = epsilon_n
        self.age_max = age_max
        self.alpha = alpha
        self.beta = beta
        self.error_decay = error_decay
        self.random_state = random_state

    def fit(self, points: np.ndarray, sample_weight: np.ndarray | None = None) -> GrowingNeuralGas:
        """Fit from scratch: two start nodes, then ``n_signals`` signals drawn from ``points``.

        ``points`` (N, D) mm, N ≥ 2; ``sample_weight`` (N,) non-negative and positive for at
        least 2 points, the relative probability of drawing each point (uniform when ``None``).
        """
        self._check_params()
        x, weight = _check_input(points, sample_weight)
        self._rng = np.random.default_rng(self.random_state)
        start = self._rng.choice(x.shape[0], size=2, replace=False, p=weight / weight.sum())
        self.nodes_ = x[start].copy()
        self.edges_ = np.zeros((0, 2), dtype=np.int64)
        self.edge_ages_ = np.zeros(0, dtype=np.int64)
        self.errors_ = np.zeros(2)
        self.n_signals_seen_ = 0
        self._apply(x, weight, self._resolved_n_signals())
        return self

    def partial_fit(
        self,
        points: np.ndarray,
        sample_weight: np.ndarray | None = None,
        n_signals: int | None = None,
    ) -> GrowingNeuralGas:
        """Apply ``n_signals`` more signals drawn from ``points``, continuing the fitted state.

        Fits from scratch (with ``n_signals`` if given) when not fitted yet. ``n_signals`` None
        means the same count as :meth:`fit` would run. Insertions keep counting λ over the
        signals of all calls since the last :meth:`fit`.
        """
        if not hasattr(self, "nodes_"):
            saved = self.n_signals
            if n_signals is not None:
                self.n_signals = n_signals
            try:
                return self.fit(points, sample_weight)
            finally:
                self.n_signals = saved
        self._check_params()
        x, weight = _check_input(points, sample_weight)
        if x.shape[1] != self.nodes_.shape[1]:
            raise ValueError(
                f"points have {x.shape[1]} dimensions, the network {self.nodes_.shape[1]}"
            )
        if not 2 <= self.nodes_.shape[0] <= self.max_nodes:
            raise ValueError(
                f"need 2 to max_nodes={self.max_nodes} nodes, have {self.nodes_.shape[0]}"
            )
        count = self._resolved_n_signals() if n_signals is None else n_signals
        if count < 0:
            raise ValueError(f"n_signals must be >= 0, got {count}")
        if not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(self.random_state)
        self._apply(x, weight, count)
        return self

    def predict(self, points: np.ndarray) -> np.ndarray:
        """Index into ``nodes_`` of the nearest node (Euclidean) of each point (M, D) → (M,)."""
        if not hasattr(self, "nodes_"):
            raise ValueError("GrowingNeuralGas is not fitted")
        x = np.asarray(points, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.nodes_.shape[1]:
            raise ValueError(f"points must be (M, {self.nodes_.shape[1]}), got {x.shape}")
        _, index = cKDTree(self.nodes_).query(x)
        return np.asarray(index, dtype=np.int64)

    def _resolved_n_signals(self) -> int:
        if self.n_signals is None:
            return 2 * self.lambda_ * self.max_nodes
        return self.n_signals

    def _check_params(self) -> None:
        checks = [
            (
                isinstance(self.max_nodes, int | np.integer) and self.max_nodes >= 2,
                "max_nodes >= 2",
            ),
            (self.n_signals is None or self.n_signals >= 0, "n_signals >= 0 or None"),
            (isinstance(self.lambda_, int | np.integer) and self.lambda_ >= 1, "lambda_ >= 1"),
            (0.0 < self.epsilon_b <= 1.0, "0 < epsilon_b <= 1"),
            (0.0 <= self.epsilon_n <= 1.0, "0 <= epsilon_n <= 1"),
            (isinstance(self.age_max, int | np.integer) and self.age_max >= 1, "age_max >= 1"),
            (0.0 < self.alpha <= 1.0, "0 < alpha <= 1"),
            (0.0 <= self.beta < 1.0, "0 <= beta < 1"),
            (self.error_decay in ("lazy", "eager"), "error_decay 'lazy' or 'eager'"),
        ]
        for ok, rule in checks:
            if not ok:
                raise ValueError(f"invalid parameter: need {rule}")

    def _apply(self, x: np.ndarray, weight: np.ndarray, count: int) -> None:
        """Unpack the public state into capacity arrays, run ``count`` signals, repack it.

        ``x`` (N, D) points (mm), ``weight`` (N,) their non-negative sampling weights.
        """
        cdf = np.cumsum(weight)
        cap = self.max_nodes
        k, dim = self.nodes_.shape
        w = np.zeros((cap, dim))
        w[:k] = self.nodes_
        err = np.zeros(cap)
        err[:k] = self.errors_
        age = np.full((cap, cap), -1, dtype=np.int32)
        i, j = self.edges_[:, 0], self.edges_[:, 1]
        age[i, j] = self.edge_ages_
        age[j, i] = self.edge_ages_
        deg = (age >= 0).sum(axis=1).astype(np.int64)
        active = np.zeros(cap, dtype=np.bool_)
        active[:k] = True
        n_seen = self.n_signals_seen_
        done = 0
        while done < count:
            size = min(_DRAW_CHUNK, count - done)
            draws = np.searchsorted(cdf, self._rng.random(size) * cdf[-1], side="right")
            signals = np.minimum(draws, x.shape[0] - 1).astype(np.int64)
            n_seen = _run_signals(
                x, signals, w, err, age, deg, active, n_seen, int(self.lambda_),
                float(self.epsilon_b), float(self.epsilon_n), int(self.age_max),
                float(self.alpha), float(self.beta), self.error_decay == "lazy",
            )  # fmt: skip
            done += size
        keep = np.flatnonzero(active)
        compact_age = age[np.ix_(keep, keep)]
        ei, ej = np.nonzero(np.triu(compact_age >= 0, k=1))
        self.nodes_ = w[keep]
        self.errors_ = err[keep]
        self.edges_ = np.column_stack([ei, ej]).astype(np.int64)
        self.edge_ages_ = compact_age[ei, ej].astype(np.int64)
        self.n_signals_seen_ = n_seen


def _check_input(
    points: np.ndarray, sample_weight: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Validate points (N, D) and weights (N,); return both as float64 arrays."""
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] < 1:
        raise ValueError(f"points must be a 2-D array (N, D), got shape {x.shape}")
    if x.shape[0] < 2:
        raise ValueError(f"need at least 2 points, got {x.shape[0]}")
    if not np.all(np.isfinite(x)):
        raise ValueError("points contain non-finite values")
    if sample_weight is None:
        weight = np.ones(x.shape[0])
    else:
        weight = np.asarray(sample_weight, dtype=np.float64)
        if weight.shape != (x.shape[0],):
            raise ValueError(f"sample_weight must have shape ({x.shape[0]},), got {weight.shape}")
        if not np.all(np.isfinite(weight)):
            raise ValueError("sample_weight contains non-finite values")
        if np.any(weight < 0):
            raise ValueError("sample_weight contains negative values")
        if np.count_nonzero(weight > 0) < 2:
            raise ValueError("sample_weight is all zero or positive for fewer than 2 points")
    return x, weight
