"""Growing Neural Gas (Fritzke) as a scikit-learn estimator (``BaseEstimator``, ``ClusterMixin``).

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
ix.   after every λ-th signal (λ = ``insertion_interval``, counted since the last ``fit``),
      while fewer than ``max_nodes`` nodes exist: take the node q of largest error and its
      neighbour f of largest error, insert r at (w_q + w_f) / 2, replace edge q–f by q–r and
      r–f (age 0), then E_q ← α E_q, E_f ← α E_f and E_r ← E_q (the new, already decreased
      value) — Fritzke's form;
x.    after every signal (and after any insertion), decrease every error: E ← E − β E;
xi.   ``fit`` runs exactly ``n_signals`` signals; growth stops once ``max_nodes`` nodes exist and
      the remaining signals only adapt positions and edges.

Plain GNG has no utility criterion (GNG-U): a node that never wins keeps the edges it has to
other never-winning nodes, since only a winner's edges age. Nodes inserted in the gap between
two separated clusters before the edge across it aged out stay there as a small stranded
component; :meth:`nearest_node` of the input points tells the nodes that win from those that
do not.

As a scikit-learn clusterer, the clusters are the graph's connected components, the objects of
the paper: ``labels_`` and :meth:`predict` give each point the component of its nearest node.

Random numbers are drawn with numpy (two start indices, then all signal indices up front), and
the per-signal loop runs compiled (:mod:`stripescan.modeling.gng_kernels`, cached numba, no
fastmath), so one seed gives the same graph bit for bit.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from stripescan.modeling.gng_kernels import neighbour_lists, pick, run_signals

# Signal indices are drawn in chunks so that very long runs do not hold all draws in memory;
# the chunk size is fixed so the draws, and hence the graph, depend only on the seed.
_DRAW_CHUNK = 1 << 20
# "auto" searches the grid from this many nodes on (3-D only): the break-even that
# benchmarks/bench_gng.py measures (gng_grid_break_even_nodes) on its surface points: 210-220
# nodes in repeated runs on this project's 2-core AMD EPYC machine, where both ran at about 1.55
# million signals/s. At 100 nodes the scan was 1.3 times as fast, at 20,000 the grid 23 times.
GRID_FROM_NODES = 220
_SEARCHES = ("auto", "brute", "grid")


class GrowingNeuralGas(ClusterMixin, BaseEstimator):
    """Growing Neural Gas network fitted to points (N, D), usually D = 3 in mm.

    Parameters
    ----------
    max_nodes:
        Largest number of nodes; insertion stops when it is reached.
    n_signals:
        Signals applied by :meth:`fit`. ``None`` means ``2 * insertion_interval * max_nodes``:
        growing from 2 to ``max_nodes`` nodes takes ``(max_nodes - 2) * insertion_interval``
        signals, so at least as many again are left to settle the graph.
    insertion_interval:
        Signals between node insertions (the paper's λ; a name ending in ``_`` would read as a
        fitted attribute to scikit-learn).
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
    neighbour_search:
        How step iii finds the two nearest nodes: ``"brute"`` scans every node, ``"grid"``
        keeps the nodes in a uniform grid of cells about 1.5 edge lengths wide (D = 3 only)
        from the start, ``"auto"`` (default) scans below :data:`GRID_FROM_NODES` nodes (the
        measured break-even, about 220) and uses the grid from there on when D = 3. All three
        give the same graph bit for bit; equal distances go to the node in the lowest slot.
    random_state:
        Seed of the numpy generator for the start nodes and the signal draws.

    Attributes (after fitting)
    --------------------------
    nodes_: (K, D) float64 node positions (mm).
    edges_: (E, 2) int64 node index pairs, i < j, sorted lexicographically.
    edge_ages_: (E,) int64 age of each edge of ``edges_``.
    errors_: (K,) float64 accumulated squared error per node (mm²).
    n_signals_seen_: signals applied since the last :meth:`fit`.
    n_features_in_: D.
    node_labels_: (K,) int64 the connected component of each node, numbered in node order.
    n_components_: the number of connected components.
    labels_: (N,) int64 the component of each fitted point's nearest node.

    The nodes, edges, ages, errors and signal count are the whole learned state:
    :meth:`partial_fit` continues from them.
    """

    def __init__(
        self,
        max_nodes: int = 250,
        *,
        n_signals: int | None = None,
        insertion_interval: int = 600,
        epsilon_b: float = 0.05,
        epsilon_n: float = 0.0006,
        age_max: int = 88,
        alpha: float = 0.5,
        beta: float = 0.0005,
        error_decay: str = "lazy",
        neighbour_search: str = "auto",
        random_state: int | None = None,
    ) -> None:
        self.max_nodes = max_nodes
        self.n_signals = n_signals
        self.insertion_interval = insertion_interval
        self.epsilon_b = epsilon_b
        self.epsilon_n = epsilon_n
        self.age_max = age_max
        self.alpha = alpha
        self.beta = beta
        self.error_decay = error_decay
        self.neighbour_search = neighbour_search
        self.random_state = random_state

    def fit(
        self, X: np.ndarray, y: None = None, sample_weight: np.ndarray | None = None
    ) -> GrowingNeuralGas:
        """Fit from scratch: two start nodes, then ``n_signals`` signals drawn from ``X``.

        ``X`` (N, D) points (mm), N ≥ 2; ``y`` is ignored (unsupervised); ``sample_weight``
        (N,) non-negative and positive for at least 2 points, the relative probability of
        drawing each point (uniform when ``None``).
        """
        return self._start(X, sample_weight, keep_generator=False)

    def _start(
        self, X: np.ndarray, sample_weight: np.ndarray | None, *, keep_generator: bool
    ) -> GrowingNeuralGas:
        """Two start nodes, then ``n_signals`` signals; the generator seeded anew unless
        ``keep_generator`` (a network that forgot everything goes on with its draws)."""
        self._check_params()
        x = validate_data(self, X, reset=not keep_generator, dtype=np.float64, ensure_min_samples=2)
        weight = _check_weight(sample_weight, x.shape[0])
        if not keep_generator:
            self._rng = np.random.default_rng(self.random_state)
        start = self._rng.choice(x.shape[0], size=2, replace=False, p=weight / weight.sum())
        self.nodes_ = x[start].copy()
        self.edges_ = np.zeros((0, 2), dtype=np.int64)
        self.edge_ages_ = np.zeros(0, dtype=np.int64)
        self.errors_ = np.zeros(2)
        self.n_signals_seen_ = 0
        self._apply(x, weight, self.fit_signals())
        self._label(x)
        return self

    def partial_fit(
        self,
        X: np.ndarray,
        y: None = None,
        sample_weight: np.ndarray | None = None,
        n_signals: int | None = None,
    ) -> GrowingNeuralGas:
        """Apply ``n_signals`` more signals drawn from ``X``, continuing the fitted state.

        Fits from scratch (with ``n_signals`` if given) when not fitted yet. ``n_signals`` None
        means the same count as :meth:`fit` would run. Insertions keep counting λ over the
        signals of all calls since the last :meth:`fit`.
        """
        if not hasattr(self, "nodes_"):
            saved = self.n_signals
            if n_signals is not None:
                self.n_signals = n_signals
            try:
                return self._start(X, sample_weight, keep_generator=hasattr(self, "_rng"))
            finally:
                self.n_signals = saved
        self._check_params()
        x = validate_data(self, X, reset=False, dtype=np.float64, ensure_min_samples=2)
        weight = _check_weight(sample_weight, x.shape[0])
        if not 2 <= self.nodes_.shape[0] <= self.max_nodes:
            raise ValueError(
                f"need 2 to max_nodes={self.max_nodes} nodes, have {self.nodes_.shape[0]}"
            )
        count = self.fit_signals() if n_signals is None else n_signals
        if count < 0:
            raise ValueError(f"n_signals must be >= 0, got {count}")
        if not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(self.random_state)
        self._apply(x, weight, count)
        self._label(x)
        return self

    def forget(self, X: np.ndarray, distance: float) -> int:
        """Remove the nodes farther than ``distance`` (mm) from every point of ``X`` (N, D),
        with their edges: what they described is gone (an obstacle taken away), and plain GNG
        would never move them, since only winners move. Returns how many were removed.

        The rest of the state is kept, so :meth:`partial_fit` continues it and inserts nodes
        again up to ``max_nodes``; when fewer than two nodes would remain nothing the network
        described is left, and it is unfitted, to start again from two nodes at the next
        :meth:`partial_fit` (its generator going on from where it stood).
        """
        check_is_fitted(self)
        x = validate_data(self, X, reset=False, dtype=np.float64)
        if len(x) == 0:
            far = np.ones(len(self.nodes_), dtype=bool)
        else:
            gap, _ = cKDTree(x).query(self.nodes_, distance_upper_bound=distance)
            far = ~np.isfinite(gap)
        removed = int(np.count_nonzero(far))
        if removed == 0:
            return 0
        if len(self.nodes_) - removed < 2:
            for name in ("nodes_", "edges_", "edge_ages_", "errors_", "node_labels_", "labels_"):
                self.__dict__.pop(name, None)
            return removed
        keep = ~far
        index = np.cumsum(keep) - 1
        kept_edges = np.all(keep[self.edges_], axis=1)
        self.nodes_ = self.nodes_[keep]
        self.errors_ = self.errors_[keep]
        self.edges_ = index[self.edges_[kept_edges]].astype(np.int64)
        self.edge_ages_ = self.edge_ages_[kept_edges]
        self.node_labels_ = self.node_labels_[keep]
        return removed

    def nearest_node(self, X: np.ndarray) -> np.ndarray:
        """Index into ``nodes_`` of the nearest node (Euclidean) of each point (M, D) → (M,)."""
        check_is_fitted(self)
        x = validate_data(self, X, reset=False, dtype=np.float64)
        _, index = cKDTree(self.nodes_).query(x)
        return np.asarray(index, dtype=np.int64)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """The connected component (``node_labels_``) of each point's nearest node, (M,)."""
        check_is_fitted(self)
        return self.node_labels_[self.nearest_node(X)]

    def _label(self, x: np.ndarray) -> None:
        """The components of the graph, and of the fitted points ``x`` through their nodes."""
        k = len(self.nodes_)
        i, j = self.edges_.T
        adjacency = coo_matrix((np.ones(len(i)), (i, j)), shape=(k, k))
        self.n_components_, labels = connected_components(adjacency, directed=False)
        self.node_labels_ = labels.astype(np.int64)
        _, nearest = cKDTree(self.nodes_).query(x)
        self.labels_ = self.node_labels_[nearest]

    def fit_signals(self) -> int:
        """The signals :meth:`fit` runs: ``n_signals``, or ``2 * insertion_interval *
        max_nodes`` when that is None."""
        if self.n_signals is None:
            return 2 * self.insertion_interval * self.max_nodes
        return self.n_signals

    def _check_params(self) -> None:
        checks = [
            (
                isinstance(self.max_nodes, int | np.integer) and self.max_nodes >= 2,
                "max_nodes >= 2",
            ),
            (self.n_signals is None or self.n_signals >= 0, "n_signals >= 0 or None"),
            (
                isinstance(self.insertion_interval, int | np.integer)
                and self.insertion_interval >= 1,
                "insertion_interval >= 1",
            ),
            (0.0 < self.epsilon_b <= 1.0, "0 < epsilon_b <= 1"),
            (0.0 <= self.epsilon_n <= 1.0, "0 <= epsilon_n <= 1"),
            (isinstance(self.age_max, int | np.integer) and self.age_max >= 1, "age_max >= 1"),
            (0.0 < self.alpha <= 1.0, "0 < alpha <= 1"),
            (0.0 <= self.beta < 1.0, "0 <= beta < 1"),
            (self.error_decay in ("lazy", "eager"), "error_decay 'lazy' or 'eager'"),
            (self.neighbour_search in _SEARCHES, "neighbour_search 'auto', 'brute' or 'grid'"),
        ]
        for ok, rule in checks:
            if not ok:
                raise ValueError(f"invalid parameter: need {rule}")

    def _apply(self, x: np.ndarray, weight: np.ndarray, count: int) -> None:
        """Unpack the public state into capacity arrays, run ``count`` signals, repack it.

        ``x`` (N, D) points (mm), ``weight`` (N,) their non-negative sampling weights.
        """
        cdf = np.cumsum(weight)
        guide = np.searchsorted(cdf, np.arange(cdf.size) * (cdf[-1] / cdf.size), side="right")
        cap = self.max_nodes
        k, dim = self.nodes_.shape
        grid_from = self._grid_from(dim)
        w = np.full((cap, dim), np.inf)
        w[:k] = self.nodes_
        err = np.zeros(cap)
        err[:k] = self.errors_
        nbr, nage, deg = neighbour_lists(
            cap,
            np.asarray(self.edges_, dtype=np.int64).reshape(-1, 2),
            np.asarray(self.edge_ages_, dtype=np.int64),
        )
        active = np.zeros(cap, dtype=np.bool_)
        active[:k] = True
        n_seen = self.n_signals_seen_
        done = 0
        while done < count:
            size = min(_DRAW_CHUNK, count - done)
            signals = pick(cdf, guide, self._rng.random(size) * cdf[-1])
            n_seen, nbr, nage = run_signals(
                x, signals, w, err, nbr, nage, deg, active, n_seen, int(self.insertion_interval),
                float(self.epsilon_b), float(self.epsilon_n), int(self.age_max),
                float(self.alpha), float(self.beta), self.error_decay == "lazy", grid_from,
            )  # fmt: skip
            done += size
        keep = np.flatnonzero(active)
        compact = np.full(cap, -1, dtype=np.int64)
        compact[keep] = np.arange(keep.size)
        listed = np.arange(nbr.shape[1]) < deg[:, None]
        ends = np.nonzero(listed)[0]
        others = nbr[listed].astype(np.int64)
        once = ends < others  # each edge is listed at both of its ends
        ei, ej = compact[ends[once]], compact[others[once]]
        order = np.argsort(ei * keep.size + ej, kind="stable")  # by (i, j)
        self.nodes_ = w[keep]
        self.errors_ = err[keep]
        self.edges_ = np.column_stack([ei[order], ej[order]]).astype(np.int64)
        self.edge_ages_ = nage[listed][once][order].astype(np.int64)
        self.n_signals_seen_ = n_seen

    def _grid_from(self, dim: int) -> int:
        """Node count from which the run searches the grid; above ``max_nodes`` for never."""
        never = self.max_nodes + 1
        if self.neighbour_search == "grid":
            if dim != 3:
                raise ValueError(f"neighbour_search='grid' needs 3-D points, got {dim}-D")
            return 0
        if self.neighbour_search == "auto" and dim == 3:
            return min(GRID_FROM_NODES, never)
        return never


def _check_weight(sample_weight: np.ndarray | None, n: int) -> np.ndarray:
    """The (n,) float64 sampling weights: uniform when None, else checked."""
    if sample_weight is None:
        return np.ones(n)
    weight = np.asarray(sample_weight, dtype=np.float64)
    if weight.shape != (n,):
        raise ValueError(f"sample_weight must have shape ({n},), got {weight.shape}")
    if not np.all(np.isfinite(weight)):
        raise ValueError("sample_weight contains non-finite values")
    if np.any(weight < 0):
        raise ValueError("sample_weight contains negative values")
    if np.count_nonzero(weight > 0) < 2:
        raise ValueError("sample_weight is all zero or positive for fewer than 2 points")
    return weight
