"""Tests of modeling.gng: the Growing Neural Gas estimator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from sklearn.base import clone
from sklearn.utils.estimator_checks import check_estimator

from stripescan.modeling import gng_kernels
from stripescan.modeling.gng import GRID_FROM_NODES, GrowingNeuralGas


def _two_clusters(n: int = 2000, gap_mm: float = 1000.0) -> np.ndarray:
    """``n`` points in each of two balls of 20 mm radius, ``gap_mm`` apart along x: (2n, 3)."""
    rng = np.random.default_rng(5)
    ball = rng.uniform(-20.0, 20.0, size=(2 * n, 3))
    ball[n:, 0] += gap_mm
    return ball


def test_line_segment_gives_ordered_chain() -> None:
    t = np.linspace(0.0, 100.0, 500)
    points = np.column_stack([t, 2.0 * t, np.zeros_like(t)])
    gng = GrowingNeuralGas(12, insertion_interval=100, n_signals=3600, random_state=0).fit(points)
    assert gng.nodes_.shape == (12, 3)
    # Ranking nodes along the line, each edge must join consecutive ranks: a connected chain.
    rank = np.empty(12, dtype=np.int64)
    rank[np.argsort(gng.nodes_[:, 0])] = np.arange(12)
    chain = sorted(tuple(sorted(rank[e])) for e in gng.edges_)
    assert chain == [(i, i + 1) for i in range(11)]
    assert np.all(np.bincount(gng.edges_.ravel(), minlength=12) <= 2)


def test_edges_are_sorted_pairs() -> None:
    gng = GrowingNeuralGas(30, insertion_interval=50, n_signals=3000, random_state=1)
    gng.fit(np.random.default_rng(0).normal(size=(500, 3)))
    e = gng.edges_
    assert e.dtype == np.int64 and np.all(e[:, 0] < e[:, 1])
    assert np.array_equal(e, np.unique(e, axis=0))
    assert gng.edge_ages_.shape == (len(e),) and np.all(gng.edge_ages_ <= gng.age_max)
    assert gng.n_signals_seen_ == 3000


def _with_a_far_node(search: str) -> tuple[GrowingNeuralGas, int]:
    """A graph of points in a 20 mm cube, then a node hung 10 m away off node 0 (never s1 or
    s2, so its edge only ages; for the grid it stretches the box far beyond the points), then
    3000 more signals; and the node count before the far node was hung."""
    points = np.random.default_rng(2).uniform(-10.0, 10.0, size=(400, 3))
    gng = GrowingNeuralGas(20, insertion_interval=10**6, n_signals=300, random_state=3)
    gng.neighbour_search = search
    gng.fit(points)
    k = gng.nodes_.shape[0]
    gng.nodes_ = np.vstack([gng.nodes_, [10000.0, 0.0, 0.0]])
    gng.errors_ = np.append(gng.errors_, 0.0)
    gng.edges_ = np.vstack([gng.edges_, [0, k]])
    gng.edge_ages_ = np.append(gng.edge_ages_, 0)
    gng.partial_fit(points, n_signals=3000)
    return gng, k


def test_unsampled_far_node_is_removed_by_edge_ageing() -> None:
    gng, k = _with_a_far_node("auto")
    assert gng.nodes_.shape[0] == k
    assert np.all(np.abs(gng.nodes_) < 100.0)


def test_growth_reaches_max_nodes_and_stops() -> None:
    points = np.random.default_rng(4).uniform(0.0, 100.0, size=(1000, 3))
    gng = GrowingNeuralGas(25, insertion_interval=20, n_signals=2000, random_state=0).fit(points)
    assert gng.nodes_.shape[0] == 25
    gng.partial_fit(points, n_signals=500)
    assert gng.nodes_.shape[0] == 25


def test_default_n_signals_documented_value() -> None:
    points = np.random.default_rng(4).uniform(0.0, 100.0, size=(200, 3))
    gng = GrowingNeuralGas(5, insertion_interval=10, random_state=0).fit(points)
    assert gng.n_signals_seen_ == 2 * 10 * 5
    assert gng.nodes_.shape[0] == 5


def test_same_seed_same_graph_other_seed_differs() -> None:
    points = np.random.default_rng(6).normal(scale=50.0, size=(800, 3))

    def run(seed: int) -> GrowingNeuralGas:
        return GrowingNeuralGas(40, insertion_interval=50, n_signals=4000, random_state=seed).fit(
            points
        )

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a.nodes_, b.nodes_) and np.array_equal(a.edges_, b.edges_)
    assert np.array_equal(a.errors_, b.errors_)
    assert not np.array_equal(a.nodes_, c.nodes_)


def test_sample_weight_concentrates_nodes() -> None:
    points = _two_clusters(gap_mm=200.0)
    heavy = points[:, 0] < 100.0
    weight = np.where(heavy, 9.0, 1.0)
    gng = GrowingNeuralGas(40, insertion_interval=50, n_signals=6000, random_state=0)
    gng.fit(points, sample_weight=weight)
    # Count the nodes that win points of each cluster (stranded gap nodes win none).
    n_heavy = np.unique(gng.nearest_node(points[heavy])).size
    n_light = np.unique(gng.nearest_node(points[~heavy])).size
    assert n_heavy > 2 * n_light


def test_zero_weight_points_are_never_drawn() -> None:
    points = _two_clusters(gap_mm=1000.0)
    weight = (points[:, 0] < 500.0).astype(float)
    gng = GrowingNeuralGas(20, insertion_interval=50, n_signals=3000, random_state=0)
    # Start nodes may land in the unweighted cluster; after that no signal goes there.
    gng.fit(points, sample_weight=weight)
    assert np.all(gng.nodes_[:, 0] < 500.0)


def test_predict_is_nearest_node() -> None:
    rng = np.random.default_rng(9)
    points = rng.normal(scale=30.0, size=(600, 3))
    gng = GrowingNeuralGas(30, insertion_interval=40, n_signals=2000, random_state=0).fit(points)
    queries = rng.normal(scale=40.0, size=(300, 3))
    brute = np.argmin(((queries[:, None, :] - gng.nodes_[None]) ** 2).sum(-1), axis=1)
    assert np.array_equal(gng.nearest_node(queries), brute)


def test_separated_clusters_give_two_components_of_live_nodes() -> None:
    points = _two_clusters()
    gng = GrowingNeuralGas(30, insertion_interval=50, n_signals=8000, random_state=0).fit(points)
    # Plain GNG strands nodes inserted in the gap (they never win, so their mutual edges never
    # age); the nodes that win some point must form one component per cluster.
    live = np.unique(gng.nearest_node(points))
    assert live.size >= 10
    e = gng.edges_[np.isin(gng.edges_, live).all(axis=1)]
    k = gng.nodes_.shape[0]
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(k, k))
    labels = connected_components(graph, directed=False)[1][live]
    side = gng.nodes_[live, 0] > 500.0
    assert len(set(labels)) == 2
    assert set(zip(labels, side, strict=True)) == {
        (labels[~side][0], False),
        (labels[side][0], True),
    }


def test_errors_decay_geometrically_between_signals() -> None:
    points = np.random.default_rng(10).uniform(0.0, 50.0, size=(300, 3))
    beta = 0.01
    gng = GrowingNeuralGas(10, insertion_interval=10**6, n_signals=200, beta=beta, random_state=0)
    gng.fit(points)
    before = gng.errors_.copy()
    assert np.all(before > 0)
    # A signal exactly at node 0 adds zero error and moves nothing but node 0's neighbours,
    # so every error only decays: E_n = E_0 (1 - β)^n.
    gng.partial_fit(np.repeat(gng.nodes_[:1], 2, axis=0), n_signals=50)
    np.testing.assert_allclose(gng.errors_, before * (1.0 - beta) ** 50, rtol=1e-12)


def test_insertion_halves_errors_and_places_node_midway() -> None:
    points = np.array([[0.0, 0.0], [10.0, 0.0]])
    gng = GrowingNeuralGas(3, insertion_interval=1, n_signals=0, beta=0.0, random_state=0).fit(
        points
    )
    gng.nodes_ = np.array([[0.0, 0.0], [10.0, 0.0]])
    gng.edges_ = np.array([[0, 1]])
    gng.edge_ages_ = np.array([0])
    gng.errors_ = np.array([4.0, 2.0])
    # The signal at node 0 adds no error; then r splits the edge 0–1 (λ = 1).
    gng.partial_fit(points[:1].repeat(2, axis=0), n_signals=1)
    assert gng.nodes_.shape[0] == 3
    moved = 10.0 - 0.0006 * 10.0
    np.testing.assert_allclose(gng.nodes_[2], [moved / 2.0, 0.0])
    np.testing.assert_allclose(gng.errors_, [2.0, 1.0, 2.0])
    assert gng.edges_.tolist() == [[0, 2], [1, 2]]


def test_partial_fit_unfitted_fits_from_scratch() -> None:
    points = np.random.default_rng(11).normal(size=(100, 2))
    gng = GrowingNeuralGas(8, insertion_interval=10, random_state=0).partial_fit(
        points, n_signals=50
    )
    assert gng.n_signals_seen_ == 50 and gng.nodes_.shape[1] == 2
    assert gng.n_signals is None


@pytest.mark.parametrize(
    ("points", "weight", "message"),
    [
        (np.zeros((5,)), None, "Expected 2D array"),
        (np.zeros((1, 3)), None, "1 sample.* a minimum of 2 is required"),
        (np.array([[0.0, 0.0, np.nan], [1.0, 1.0, 1.0]]), None, "Input X contains NaN"),
        (np.zeros((3, 3)), np.array([1.0, -1.0, 1.0]), "negative"),
        (np.zeros((3, 3)), np.zeros(3), "all zero"),
        (np.zeros((3, 3)), np.ones(2), "shape"),
        (np.zeros((3, 3)), np.array([1.0, np.inf, 1.0]), "non-finite"),
    ],
)
def test_invalid_input_raises(points: np.ndarray, weight: np.ndarray | None, message: str) -> None:
    with pytest.raises(ValueError, match=message):  # scikit-learn's messages for X
        GrowingNeuralGas(5, n_signals=10).fit(points, sample_weight=weight)


@pytest.mark.parametrize(
    "params",
    [
        {"max_nodes": 1},
        {"insertion_interval": 0},
        {"epsilon_b": 0.0},
        {"age_max": 0},
        {"beta": 1.0},
    ],
)
def test_invalid_parameters_raise(params: dict) -> None:
    with pytest.raises(ValueError, match="invalid parameter"):
        GrowingNeuralGas(**{"n_signals": 10, **params}).fit(np.zeros((3, 3)))


def test_predict_checks_dimension_and_fitted() -> None:
    with pytest.raises(ValueError, match="not fitted"):
        GrowingNeuralGas().nearest_node(np.zeros((1, 3)))
    gng = GrowingNeuralGas(5, n_signals=10, random_state=0).fit(np.eye(3))
    with pytest.raises(ValueError, match="expecting 3 features"):
        gng.nearest_node(np.zeros((1, 2)))


def test_lazy_and_eager_error_decay_give_the_same_graph():
    rng = np.random.default_rng(5)
    points = rng.uniform(0.0, 100.0, size=(2_000, 3))
    graphs = [
        GrowingNeuralGas(40, n_signals=30_000, random_state=3, error_decay=decay).fit(points)
        for decay in ("lazy", "eager")
    ]
    lazy, eager = graphs
    np.testing.assert_array_equal(lazy.edges_, eager.edges_)
    np.testing.assert_allclose(lazy.nodes_, eager.nodes_, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lazy.errors_, eager.errors_, rtol=1e-9)


def _graph(gng: GrowingNeuralGas) -> tuple[np.ndarray, ...]:
    return gng.nodes_, gng.edges_, gng.edge_ages_, gng.errors_


def _assert_same_graph(a: GrowingNeuralGas, b: GrowingNeuralGas) -> None:
    for x, y in zip(_graph(a), _graph(b), strict=True):
        assert x.dtype == y.dtype and np.array_equal(x, y)


def _fit_each_search(points: np.ndarray, **params) -> list[GrowingNeuralGas]:
    return [
        GrowingNeuralGas(**params, neighbour_search=search).fit(points)
        for search in ("brute", "grid", "auto")
    ]


def test_grid_gives_the_brute_graph_bit_for_bit() -> None:
    rng = np.random.default_rng(12)
    points = rng.uniform(0.0, 300.0, size=(20_000, 3))
    points[np.arange(len(points)), rng.integers(0, 3, len(points))] = 0.0
    brute, grid, auto = _fit_each_search(
        points, max_nodes=300, insertion_interval=20, n_signals=12_000, random_state=4
    )
    assert brute.nodes_.shape[0] == 300 > GRID_FROM_NODES  # auto switched to the grid mid-run
    _assert_same_graph(brute, grid)
    _assert_same_graph(brute, auto)


def test_grid_breaks_distance_ties_like_the_scan() -> None:
    # Integer lattice points; the winner jumps onto the signal and its neighbours halfway, so
    # nodes stay on a half-integer lattice: nodes at exactly equal distances from a signal are
    # common, and the lowest slot must win (with ties broken by visiting order, this differs).
    points = np.stack(np.meshgrid(*[np.arange(8.0)] * 3), axis=-1).reshape(-1, 3)
    graphs = _fit_each_search(
        points,
        max_nodes=120,
        insertion_interval=10,
        n_signals=3_000,
        epsilon_b=1.0,
        epsilon_n=0.5,
        random_state=1,
    )
    for other in graphs[1:]:
        _assert_same_graph(graphs[0], other)


def test_grid_follows_nodes_across_cells_and_removals() -> None:
    rng = np.random.default_rng(13)
    here = rng.uniform(0.0, 100.0, size=(5_000, 3))
    graphs = _fit_each_search(
        here, max_nodes=200, insertion_interval=20, n_signals=5_000, age_max=5, random_state=2
    )
    for gng in graphs:
        # No insertions while the data drift 150 mm in x: the winners follow across many cells,
        # and nodes left behind lose their edges by ageing and are removed.
        gng.insertion_interval = 10**6
        for step in range(1, 31):
            gng.partial_fit(here + [5.0 * step, 0.0, 2.0 * step], n_signals=2_000)
        assert gng.nodes_.shape[0] < 170
        assert np.all(gng.nodes_[np.unique(gng.nearest_node(here + [150.0, 0.0, 60.0])), 0] > 140.0)
        # Insertions again fill the freed slots.
        gng.insertion_interval = 20
        gng.partial_fit(here, n_signals=2_000)
    for other in graphs[1:]:
        _assert_same_graph(graphs[0], other)


def test_grid_drops_a_far_node_like_the_scan() -> None:
    runs = [_with_a_far_node(search) for search in ("brute", "grid")]
    assert all(gng.nodes_.shape[0] == k for gng, k in runs)
    _assert_same_graph(*(gng for gng, _ in runs))


def test_grid_search_matches_brute_search_under_moves_and_removals() -> None:
    rng = np.random.default_rng(14)
    cap = 400
    w = np.full((cap, 3), np.inf)
    w[:300] = rng.uniform(0.0, 100.0, size=(300, 3))
    w[1] = w[0] + [5.0, 0.0, 0.0]  # the one edge, 0–1, sets the cell size
    active = np.zeros(cap, dtype=np.bool_)
    active[:300] = True
    nbr, _, deg = gng_kernels.neighbour_lists(cap, np.array([[0, 1]]), np.array([0]))
    lo, hi = np.full(3, -50.0), np.full(3, 150.0)
    geom, shape, head, links = gng_kernels._grid_build(w, active, 300, nbr, deg, lo, hi)
    assert shape.prod() > 1000 and geom[3] < 20.0  # small cells: most moves cross some
    for step in range(3000):
        i = int(rng.integers(0, cap))
        if active[i] and rng.random() < 0.1 and active.sum() > 2:
            active[i] = False
            w[i] = np.inf
            gng_kernels._grid_remove(head, links, i)
        elif active[i]:
            # Small and large moves, some onto cell faces and beyond the box's border.
            w[i] += rng.normal(scale=rng.choice([0.5, 20.0]), size=3)
            if step % 7 == 0:
                w[i, 0] = np.floor(w[i, 0] / geom[3]) * geom[3] + geom[0]
            w[i] = np.clip(w[i], lo, hi)
            gng_kernels._grid_moved(geom, shape, head, links, w, i)
        else:
            active[i] = True
            w[i] = rng.uniform(0.0, 100.0, size=3)
            gng_kernels._grid_insert(geom, shape, head, links, w, i)
        x = rng.uniform(lo, hi)
        assert gng_kernels._grid_two_nearest(
            geom, shape, head, links, w, x[0], x[1], x[2]
        ) == gng_kernels._brute_two_nearest(w, cap, x)


def test_grid_search_breaks_exact_ties_by_slot() -> None:
    # Nodes on an integer lattice in shuffled slots; queries on lattice points (one node at 0,
    # six tied at 1) and at cell centres (eight tied at sqrt(3)/2).
    rng = np.random.default_rng(18)
    lattice = np.stack(np.meshgrid(*[np.arange(10.0)] * 3), axis=-1).reshape(-1, 3)
    w = lattice[rng.permutation(len(lattice))]
    active = np.ones(len(w), dtype=np.bool_)
    nbr, _, deg = gng_kernels.neighbour_lists(len(w), np.array([[0, 1]]), np.array([0]))
    lo, hi = np.zeros(3), np.full(3, 9.0)
    grid = gng_kernels._grid_build(w, active, len(w), nbr, deg, lo, hi)
    for x in np.concatenate([lattice[::7], lattice[::11] + 0.5]):
        found = gng_kernels._grid_two_nearest(*grid, w, x[0], x[1], x[2])
        assert found == gng_kernels._brute_two_nearest(w, len(w), x)


def test_pick_matches_searchsorted() -> None:
    rng = np.random.default_rng(15)
    weight = rng.exponential(size=1000) * (rng.random(1000) < 0.7)  # zeros: flat cdf steps
    cdf = np.cumsum(weight)
    for buckets in (1, 37, 1000, 5000):
        guide = np.searchsorted(cdf, np.arange(buckets) * (cdf[-1] / buckets), side="right")
        values = np.concatenate([rng.random(20_000) * cdf[-1], cdf[:50], [0.0, cdf[-1]]])
        expected = np.minimum(np.searchsorted(cdf, values, side="right"), cdf.size - 1)
        assert np.array_equal(gng_kernels.pick(cdf, guide, values), expected)


def test_more_edges_than_list_slots_round_trip() -> None:
    # A star: node 0 with 39 edges, more than a neighbour list starts with.
    points = np.random.default_rng(16).normal(size=(500, 3))
    gng = GrowingNeuralGas(60, insertion_interval=10**6, n_signals=0, random_state=0).fit(points)
    gng.nodes_ = np.random.default_rng(17).normal(size=(40, 3))
    gng.errors_ = np.zeros(40)
    gng.edges_ = np.column_stack([np.zeros(39, dtype=np.int64), np.arange(1, 40)])
    gng.edge_ages_ = np.arange(39, dtype=np.int64)
    gng.partial_fit(points, n_signals=0)
    assert np.array_equal(gng.edges_[:, 1], np.arange(1, 40))
    assert np.array_equal(gng.edge_ages_, np.arange(39))
    gng.age_max = 1000
    gng.partial_fit(points, n_signals=500)
    assert np.bincount(gng.edges_.ravel()).max() > 16


def test_neighbour_search_parameter_is_checked() -> None:
    with pytest.raises(ValueError, match="neighbour_search"):
        GrowingNeuralGas(5, n_signals=10, neighbour_search="kd").fit(np.eye(3))
    with pytest.raises(ValueError, match="3-D"):
        GrowingNeuralGas(5, n_signals=10, neighbour_search="grid").fit(np.eye(2))
    # "auto" scans where the grid cannot be used.
    GrowingNeuralGas(5, n_signals=10, random_state=0).fit(np.eye(2))


# scikit-learn's checks that cannot hold for this estimator, and why.
NOT_FOR_GNG = {
    "check_sample_weight_equivalence_on_dense_data": "signals are drawn at random with "
    "probability by weight: a weight of 2 and a repeated point give the same distribution "
    "of draws, not the same draws, so not the same graph",
}


def test_scikit_learn_accepts_the_estimator() -> None:
    """Every check of check_estimator passes but the one above; 49 of its 53 pass, two skip
    (pandas, the array API, not installed)."""
    check_estimator(
        GrowingNeuralGas(max_nodes=20, random_state=0), expected_failed_checks=NOT_FOR_GNG
    )


def test_clone_params_and_fit_predict() -> None:
    rng = np.random.default_rng(0)
    blobs = np.vstack([rng.normal(centre, 5.0, (60, 3)) for centre in ((0, 0, 0), (300, 0, 0))])
    gng = GrowingNeuralGas(20, n_signals=20_000, insertion_interval=50, random_state=1)
    twin = clone(gng)
    assert twin.get_params() == gng.get_params() and not hasattr(twin, "nodes_")
    labels = twin.fit_predict(blobs)
    # A node stranded between the blobs (it never wins) is a component of its own.
    assert twin.n_components_ >= 2 and np.array_equal(labels, twin.labels_)
    assert len(set(labels[:60])) == 1 and len(set(labels[60:])) == 1 and labels[0] != labels[60]
    assert np.array_equal(twin.predict(blobs), labels)
    assert twin.set_params(max_nodes=10).max_nodes == 10


def test_forget_removes_the_nodes_of_what_is_gone_and_partial_fit_grows_back() -> None:
    points = _two_clusters(gap_mm=300.0)
    gng = GrowingNeuralGas(40, insertion_interval=50, n_signals=8000, random_state=0).fit(points)
    left = points[points[:, 0] < 150.0]  # the right ball is taken away
    kept_before = gng.nodes_[gng.nodes_[:, 0] < 150.0]
    removed = gng.forget(left, distance=20.0)
    assert removed == 40 - len(gng.nodes_) > 0
    # Only nodes far from every remaining point went (the gap's strays and the right ball's).
    assert np.all(gng.nodes_[:, 0] < 150.0)
    assert len(gng.nodes_) <= len(kept_before)
    assert gng.edges_.max() < len(gng.nodes_) and len(gng.edge_ages_) == len(gng.edges_)
    assert len(gng.errors_) == len(gng.nodes_)
    seen = gng.n_signals_seen_
    gng.partial_fit(left, n_signals=4000)
    assert len(gng.nodes_) == 40 and gng.n_signals_seen_ == seen + 4000  # grown back, continued
    assert np.all(np.abs(gng.nodes_).max(axis=1) < 25.0)  # all on the ball that is left


def test_forgetting_everything_starts_again_from_two_nodes_with_the_draws_going_on() -> None:
    points = _two_clusters(gap_mm=300.0)
    gng = GrowingNeuralGas(10, insertion_interval=50, n_signals=1000, random_state=0).fit(points)
    elsewhere = points + 5000.0
    assert gng.forget(elsewhere, distance=20.0) == 10
    assert not hasattr(gng, "nodes_")
    gng.partial_fit(elsewhere, n_signals=1000)
    again = GrowingNeuralGas(10, insertion_interval=50, n_signals=1000, random_state=0)
    again.fit(elsewhere)
    assert np.all(gng.nodes_[:, 0] > 4000.0)
    assert not np.array_equal(gng.nodes_, again.nodes_)  # the generator went on, not reseeded
