"""The compiled kernels of :class:`~stripescan.modeling.gng.GrowingNeuralGas` (numba, cached,
no fastmath), as scikit-learn keeps ``_k_means_lloyd`` beside ``KMeans``: the per-signal loop of
the paper's steps ii–x, the node insertion, the two-nearest search and the signal draws.

The loop keeps the graph in fixed-capacity arrays: positions (max_nodes, D), errors, and for
each node a list of neighbour slots and edge ages, so a signal costs the two-nearest search plus
work on the winner's few edges, whatever the node count. The two-nearest search is a scan over
all nodes or, for D = 3 and enough nodes, a uniform grid over the nodes after Fišer, Faigl &
Kulich, "Growing Neural Gas Efficiently" (Neurocomputing 2013), which visits only the cells near
the signal. Both find the same two nodes, ties in distance going to the lowest slot, so the
search changes the speed and never the graph.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Neighbour slots per node to start with; a node needing more doubles the width for all nodes.
# 3-D GNG nodes seldom have more than 10 edges.
_START_WIDTH = 16
# Cell edge in units of the mean edge length of the graph. Edges join neighbouring nodes, so
# their length follows the node spacing whether the nodes lie along a curve, on a surface or in
# a volume, and the two nearest are then nearly always within the first ring.
_CELL_PER_EDGE = 1.5
# Cells per node slot at most (8 bytes each), so that far nodes stretching the box, or a very
# large graph on a surface (cells grow as nodes^1.5 there), cannot blow up memory. 20,000 nodes
# of the benchmark's surface need 5 per slot.
_MAX_CELLS_PER_SLOT = 8
# Relative margin on the distance tests: a node binned across a cell face by rounding, or a
# distance rounded down, must not let the search skip a node that ties or wins.
_MARGIN = 1e-9
_NEXT, _PREV, _CELL = 0, 1, 2
_GridArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@njit(cache=True)
def pick(cdf: np.ndarray, guide: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Point drawn by each of ``values`` in [0, cdf[-1]]: ``searchsorted(cdf, values, "right")``
    clipped to the last point, found from a guide table instead of a binary search.

    ``guide[b]`` is about that index at the start of bucket b of ``len(guide)`` equal buckets of
    the values; the walk from there tests ``cdf`` itself, so the index is exact even where the
    guide is off by rounding. A draw's bucket holds ``len(cdf) / len(guide)`` points on average.
    """
    n = cdf.shape[0]
    m = guide.shape[0]
    per_value = m / cdf[n - 1]
    picked = np.empty(values.shape[0], dtype=np.int64)
    for t in range(values.shape[0]):
        v = values[t]
        j = guide[min(int(v * per_value), m - 1)]
        while j > 0 and cdf[j - 1] > v:
            j -= 1
        while j < n and cdf[j] <= v:
            j += 1
        picked[t] = min(j, n - 1)
    return picked


@njit(cache=True)
def _sq_dist3(w: np.ndarray, i: int, x0: float, x1: float, x2: float) -> float:
    """Squared distance (mm²) from node ``w[i]`` to (x0, x1, x2), summed x, y, z in that order.

    The same order as a loop over the coordinates, so the brute and grid searches and the
    general-D loop round alike.
    """
    a = x0 - w[i, 0]
    b = x1 - w[i, 1]
    c = x2 - w[i, 2]
    return a * a + b * b + c * c


@njit(cache=True)
def _offer(
    i: int, d: float, s1: int, d1: float, s2: int, d2: float
) -> tuple[int, float, int, float]:
    """Rank slot ``i`` at squared distance ``d`` into the best two (s1, d1), (s2, d2).

    Candidates order by (distance, slot), so ties go to the lowest slot in any visiting order.
    """
    if d < d2 or (d == d2 and i < s2):
        if d < d1 or (d == d1 and i < s1):
            return i, d, s1, d1
        return s1, d1, i, d
    return s1, d1, s2, d2


@njit(cache=True)
def _brute_two_nearest(w: np.ndarray, top: int, xi: np.ndarray) -> tuple[int, float, int, float]:
    """Nearest and second nearest of slots ``[0, top)`` of ``w`` (cap, D) mm to ``xi`` (D,) mm,
    with their squared distances (mm²).

    Free slots hold +inf positions, so they are never picked and need no test. Slots come in
    increasing order, so strict comparisons rank ties by slot as :func:`_offer` does;
    that function's general tie test here costs a fifth of the scan's speed. D = 3 takes an
    unrolled loop, which rounds as the general loop does.
    """
    dim = w.shape[1]
    s1 = -1
    s2 = -1
    d1 = np.inf
    d2 = np.inf
    for i in range(top):
        if dim == 3:
            d = _sq_dist3(w, i, xi[0], xi[1], xi[2])
        else:
            d = 0.0
            for k in range(dim):
                diff = xi[k] - w[i, k]
                d += diff * diff
        if d < d2:
            if d < d1:
                s2, d2, s1, d1 = s1, d1, i, d
            else:
                s2, d2 = i, d
    return s1, d1, s2, d2


# The uniform grid. The nodes are binned into cubic cells that are linked lists of slots; a node
# leaving its cell is re-binned. The search visits rings of cells around the signal's cell
# (ring r: the cells at Chebyshev distance r), skips cells farther than the second nearest found
# so far, and stops once every cell not visited lies farther than that. Candidates are ranked by
# (distance, slot) with the distances of _sq_dist3, as the scan ranks them, so the two searches
# agree to the bit. The grid is four arrays, passed separately rather than as a tuple: numba
# counts references at every field read of a tuple of arrays, which cost more than the search.
#   geom (6,) float64: lower corner x, y, z of cell (0, 0, 0) (mm), cell edge h (mm), 1 / h
#       (1/mm), and the absolute margin of the distance tests (mm);
#   shape (3,) int64: cells along x, y, z;
#   head (cells,) int64: first slot of each cell, -1 if empty (flat cell (i ny + j) nz + k);
#   links (cap, 3) int64: per slot the next and previous slot of its cell (-1 at the ends) and
#       its flat cell (-1 if not binned).
@njit(cache=True)
def _grid_empty() -> _GridArrays:
    """A grid of one cell binning no slot, standing in until a real one is built."""
    head = -np.ones(1, dtype=np.int64)
    return np.ones(6), np.ones(3, dtype=np.int64), head, np.zeros((0, 3), dtype=np.int64)


@njit(cache=True)
def _grid_build(
    w: np.ndarray,
    active: np.ndarray,
    top: int,
    nbr: np.ndarray,
    deg: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> _GridArrays:
    """Bin the active nodes among slots ``[0, top)`` of ``w`` (cap, 3) mm into a new grid.

    The grid spans the box ``lo``–``hi`` (3,) mm of the signals still to come, widened to the
    nodes: nodes only move toward signals and are inserted between nodes, so they stay in it.
    Cells are ``_CELL_PER_EDGE`` mean edge lengths wide (the lists ``nbr``, ``deg`` give the
    edges), fewer and wider if there would be more than ``_MAX_CELLS_PER_SLOT`` per slot.
    """
    cap = w.shape[0]
    geom = np.empty(6)
    box_hi = hi.copy()
    for k in range(3):  # element loops: numba's checked slice copies compile for seconds
        geom[k] = lo[k]
    length = 0.0
    ends = 0
    for i in range(top):
        if active[i]:
            for k in range(3):
                geom[k] = min(geom[k], w[i, k])
                box_hi[k] = max(box_hi[k], w[i, k])
            for p in range(deg[i]):
                length += np.sqrt(_sq_dist3(w, nbr[i, p], w[i, 0], w[i, 1], w[i, 2]))
                ends += 1
    largest = 0.0
    scale = 0.0
    for k in range(3):
        largest = max(largest, box_hi[k] - geom[k])
        scale = max(scale, abs(geom[k]), abs(box_hi[k]))
    h = _CELL_PER_EDGE * length / ends if ends else 0.0
    if not h > 0.0:  # no edges yet, or all of length 0
        h = largest if largest > 0.0 else 1.0
    shape = np.empty(3, dtype=np.int64)
    while True:
        for k in range(3):
            shape[k] = max(1, int(np.ceil((box_hi[k] - geom[k]) / h)))
        if shape[0] * shape[1] * shape[2] <= _MAX_CELLS_PER_SLOT * cap:
            break
        h *= 1.25
    geom[3] = h
    geom[4] = 1.0 / h
    geom[5] = _MARGIN * (scale + h)
    head = -np.ones(shape[0] * shape[1] * shape[2], dtype=np.int64)
    links = -np.ones((cap, 3), dtype=np.int64)
    for i in range(top):
        if active[i]:
            _grid_insert(geom, shape, head, links, w, i)
    return geom, shape, head, links


@njit(cache=True)
def _grid_axis_cell(geom: np.ndarray, shape: np.ndarray, k: int, x: float) -> int:
    """Cell index along axis ``k`` of coordinate ``x`` (mm), clamped into the grid."""
    c = int(np.floor((x - geom[k]) * geom[4]))
    return min(max(c, 0), shape[k] - 1)


@njit(cache=True)
def _grid_cell(geom: np.ndarray, shape: np.ndarray, w: np.ndarray, i: int) -> int:
    cx = _grid_axis_cell(geom, shape, 0, w[i, 0])
    cy = _grid_axis_cell(geom, shape, 1, w[i, 1])
    return (cx * shape[1] + cy) * shape[2] + _grid_axis_cell(geom, shape, 2, w[i, 2])


@njit(cache=True)
def _grid_link(head: np.ndarray, links: np.ndarray, i: int, c: int) -> None:
    first = head[c]
    links[i, _NEXT] = first
    links[i, _PREV] = -1
    if first >= 0:
        links[first, _PREV] = i
    head[c] = i
    links[i, _CELL] = c


@njit(cache=True)
def _grid_remove(head: np.ndarray, links: np.ndarray, i: int) -> None:
    """Take slot ``i`` out of its cell."""
    before = links[i, _PREV]
    after = links[i, _NEXT]
    if before >= 0:
        links[before, _NEXT] = after
    else:
        head[links[i, _CELL]] = after
    if after >= 0:
        links[after, _PREV] = before
    links[i, _CELL] = -1


@njit(cache=True)
def _grid_insert(
    geom: np.ndarray, shape: np.ndarray, head: np.ndarray, links: np.ndarray, w: np.ndarray, i: int
) -> None:
    """Bin slot ``i`` at its position ``w[i]``."""
    _grid_link(head, links, i, _grid_cell(geom, shape, w, i))


@njit(cache=True)
def _grid_moved(
    geom: np.ndarray, shape: np.ndarray, head: np.ndarray, links: np.ndarray, w: np.ndarray, i: int
) -> None:
    """Re-bin slot ``i`` after its position ``w[i]`` changed, if it left its cell."""
    c = _grid_cell(geom, shape, w, i)
    if c != links[i, _CELL]:
        _grid_remove(head, links, i)
        _grid_link(head, links, i, c)


@njit(cache=True)
def _grid_gap2(geom: np.ndarray, k: int, c: int, x: float) -> float:
    """Squared distance (mm²) along axis ``k`` from ``x`` to the slab of cells ``c``, less the
    margin, so that no node binned there can be nearer."""
    low = geom[k] + c * geom[3]
    gap = max(low - x, x - (low + geom[3])) - geom[5]
    return gap * gap if gap > 0.0 else 0.0


@njit(cache=True)
def _grid_two_nearest(
    geom: np.ndarray,
    shape: np.ndarray,
    head: np.ndarray,
    links: np.ndarray,
    w: np.ndarray,
    x0: float,
    x1: float,
    x2: float,
) -> tuple[int, float, int, float]:
    """Nearest and second nearest binned slot to (x0, x1, x2) mm with squared distances (mm²).

    Needs at least two binned slots.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    h = geom[3]
    cx = _grid_axis_cell(geom, shape, 0, x0)
    cy = _grid_axis_cell(geom, shape, 1, x1)
    cz = _grid_axis_cell(geom, shape, 2, x2)
    s1 = -1
    s2 = -1
    d1 = np.inf
    d2 = np.inf
    r = 0
    while True:
        for i in range(max(cx - r, 0), min(cx + r, nx - 1) + 1):
            gx = _grid_gap2(geom, 0, i, x0)
            for j in range(max(cy - r, 0), min(cy + r, ny - 1) + 1):
                gxy = gx + _grid_gap2(geom, 1, j, x1)
                if gxy > d2 * (1.0 + _MARGIN):
                    continue
                # Inside the ring's x and y extent only the z faces belong to ring r.
                if abs(i - cx) == r or abs(j - cy) == r:
                    k_step = 1
                    k_first = max(cz - r, 0)
                    k_last = min(cz + r, nz - 1)
                else:
                    k_step = 2 * r
                    k_first = cz - r
                    k_last = cz + r
                base = (i * ny + j) * nz
                for k in range(k_first, k_last + 1, k_step):
                    if k < 0 or k >= nz or gxy + _grid_gap2(geom, 2, k, x2) > d2 * (1.0 + _MARGIN):
                        continue
                    s = head[base + k]
                    while s >= 0:
                        s1, d1, s2, d2 = _offer(s, _sq_dist3(w, s, x0, x1, x2), s1, d1, s2, d2)
                        s = links[s, _NEXT]
        # Every node not yet seen lies beyond a face of the cube of rings 0..r; faces at the
        # grid's border have nothing beyond them.
        bound = np.inf
        if cx - r > 0:
            bound = min(bound, x0 - (geom[0] + (cx - r) * h))
        if cx + r < nx - 1:
            bound = min(bound, geom[0] + (cx + r + 1) * h - x0)
        if cy - r > 0:
            bound = min(bound, x1 - (geom[1] + (cy - r) * h))
        if cy + r < ny - 1:
            bound = min(bound, geom[1] + (cy + r + 1) * h - x1)
        if cz - r > 0:
            bound = min(bound, x2 - (geom[2] + (cz - r) * h))
        if cz + r < nz - 1:
            bound = min(bound, geom[2] + (cz + r + 1) * h - x2)
        if bound == np.inf:
            return s1, d1, s2, d2
        bound -= geom[5]
        if s2 >= 0 and bound > 0.0 and d2 * (1.0 + _MARGIN) < bound * bound:
            return s1, d1, s2, d2
        r += 1


@njit(cache=True)
def _slot_of(nbr: np.ndarray, deg: np.ndarray, a: int, b: int) -> int:
    """Position of node ``b`` in node ``a``'s neighbour list, -1 if they share no edge."""
    for p in range(deg[a]):
        if nbr[a, p] == b:
            return p
    return -1


@njit(cache=True)
def _drop(nbr: np.ndarray, nage: np.ndarray, deg: np.ndarray, a: int, p: int) -> None:
    """Delete entry ``p`` of ``a``'s neighbour list; its last entry fills the gap."""
    last = deg[a] - 1
    nbr[a, p] = nbr[a, last]
    nage[a, p] = nage[a, last]
    deg[a] = last


@njit(cache=True)
def _disconnect(nbr: np.ndarray, nage: np.ndarray, deg: np.ndarray, a: int, p: int) -> int:
    """Remove the edge in entry ``p`` of ``a``'s list from both ends; return the other end."""
    b = nbr[a, p]
    _drop(nbr, nage, deg, a, p)
    _drop(nbr, nage, deg, b, _slot_of(nbr, deg, b, a))
    return b


@njit(cache=True)
def _connect(
    nbr: np.ndarray, nage: np.ndarray, deg: np.ndarray, a: int, b: int
) -> tuple[np.ndarray, np.ndarray]:
    """Add edge a–b of age 0 (absent before); return the lists, widened if a row was full."""
    width = nbr.shape[1]
    if max(deg[a], deg[b]) == width:
        wider = np.zeros((nbr.shape[0], 2 * width), dtype=np.int64)
        older = np.zeros((nbr.shape[0], 2 * width), dtype=np.int64)
        for i in range(nbr.shape[0]):
            for p in range(deg[i]):
                wider[i, p] = nbr[i, p]
                older[i, p] = nage[i, p]
        nbr, nage = wider, older
    nbr[a, deg[a]] = b
    nage[a, deg[a]] = 0
    nbr[b, deg[b]] = a
    nage[b, deg[b]] = 0
    deg[a] += 1
    deg[b] += 1
    return nbr, nage


@njit(cache=True)
def neighbour_lists(
    cap: int, edges: np.ndarray, ages: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Neighbour lists for ``cap`` slots of the edges (E, 2) int64 with ages (E,) int64.

    Returns ``nbr`` and ``nage`` (cap, width) int64, each edge at both ends, and ``deg`` (cap,)
    int64, the entries in use per slot.
    """
    nbr = np.zeros((cap, _START_WIDTH), dtype=np.int64)
    nage = np.zeros((cap, _START_WIDTH), dtype=np.int64)
    deg = np.zeros(cap, dtype=np.int64)
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        nbr, nage = _connect(nbr, nage, deg, a, b)
        nage[a, deg[a] - 1] = ages[e]
        nage[b, deg[b] - 1] = ages[e]
    return nbr, nage, deg


@njit(cache=True)
def run_signals(
    points: np.ndarray,
    signals: np.ndarray,
    w: np.ndarray,
    err: np.ndarray,
    nbr: np.ndarray,
    nage: np.ndarray,
    deg: np.ndarray,
    active: np.ndarray,
    n_seen: int,
    insertion_interval: int,
    epsilon_b: float,
    epsilon_n: float,
    age_max: int,
    alpha: float,
    beta: float,
    lazy: bool,
    grid_from: int,
) -> tuple[int, np.ndarray, np.ndarray]:
    """Apply the signals ``points[signals]`` to the graph state in place.

    Returns the new signal count and the neighbour lists, which are new arrays if a node needed
    more slots than ``nbr`` had.

    With ``lazy`` the decay E <- E - beta E of step x is kept as one common factor instead of
    being applied to every node after every signal (Fišer, Faigl & Kulich 2013): ``err`` then
    holds E / scale while the loop runs, which orders the nodes the same way, and is turned
    back into E at the end. The same arithmetic up to rounding, and no pass over all nodes.

    The two nearest nodes come from a scan over all slots, or from the uniform grid once
    ``grid_from`` nodes exist (D = 3 only); both give the same slots, so the same graph. The
    grid spans the signals of this call and is rebuilt whenever the node count has doubled or
    halved since it was built, which adapts its cells to the node spacing.

    State, all with capacity ``cap`` = max_nodes: ``w`` (cap, D) node positions (mm), +inf in
    free slots; ``err`` (cap,) accumulated squared errors (mm²); ``nbr`` (cap, width) int64
    neighbour slots of each node and ``nage`` (cap, width) int64 the ages of those edges, each
    edge listed at both ends, the first ``deg[i]`` entries in use; ``active`` (cap,) whether a
    slot holds a node. Free slots are reused lowest first, which keeps the run deterministic.
    """
    cap, dim = w.shape
    n_active = 0
    top = 0  # no node in slots [top, cap)
    for i in range(cap):
        if active[i]:
            n_active += 1
            top = i + 1
    geom, shape, head, links = _grid_empty()
    gridded = False
    grid_nodes = 0  # nodes when the grid was built
    sig_lo = np.inf * np.ones(3)
    sig_hi = -sig_lo
    if grid_from <= cap:
        for t in range(signals.shape[0]):
            for k in range(3):
                sig_lo[k] = min(sig_lo[k], points[signals[t], k])
                sig_hi[k] = max(sig_hi[k], points[signals[t], k])
    scale = 1.0
    for t in range(signals.shape[0]):
        xi = points[signals[t]]
        # iii: nearest and second nearest by squared Euclidean distance (ties: lowest slot).
        if n_active >= grid_from or gridded:
            if not gridded or n_active > 2 * grid_nodes or 2 * n_active < grid_nodes:
                geom, shape, head, links = _grid_build(w, active, top, nbr, deg, sig_lo, sig_hi)
                gridded = True
                grid_nodes = n_active
            s1, d1, s2, d2 = _grid_two_nearest(geom, shape, head, links, w, xi[0], xi[1], xi[2])
        else:
            s1, d1, s2, d2 = _brute_two_nearest(w, top, xi)
        # iv, vi and viii in one pass over s1's list: only s1's edges age, so only they can
        # pass age_max; the edge to s2 is reset by vii and never removed.
        p = 0
        while p < deg[s1]:
            j = nbr[s1, p]
            for k in range(dim):
                w[j, k] += epsilon_n * (xi[k] - w[j, k])
            grown = nage[s1, p] + 1
            if grown > age_max and j != s2:
                _disconnect(nbr, nage, deg, s1, p)  # the list's last entry moves to p
                if deg[j] == 0:
                    active[j] = False
                    err[j] = 0.0
                    w[j] = np.inf
                    n_active -= 1
                    if gridded:
                        _grid_remove(head, links, j)
                elif gridded:
                    _grid_moved(geom, shape, head, links, w, j)
                continue
            nage[s1, p] = grown
            nage[j, _slot_of(nbr, deg, j, s1)] = grown
            if gridded:
                _grid_moved(geom, shape, head, links, w, j)
            p += 1
        # v: error before moving s1.
        err[s1] += d1 / scale
        for k in range(dim):
            w[s1, k] += epsilon_b * (xi[k] - w[s1, k])
        if gridded:
            _grid_moved(geom, shape, head, links, w, s1)
        # vii
        p = _slot_of(nbr, deg, s1, s2)
        if p < 0:
            nbr, nage = _connect(nbr, nage, deg, s1, s2)
        else:
            nage[s1, p] = 0
            nage[s2, _slot_of(nbr, deg, s2, s1)] = 0
        n_seen += 1
        # ix
        if n_seen % insertion_interval == 0 and n_active < cap:
            q = -1
            for i in range(top):
                if active[i] and (q < 0 or err[i] > err[q]):
                    q = i
            f = -1
            for p in range(deg[q]):
                j = nbr[q, p]
                if f < 0 or err[j] > err[f] or (err[j] == err[f] and j < f):
                    f = j
            # A node without edges (only possible in a hand-made start state) cannot be split.
            if f >= 0:
                r, nbr, nage = _insert(w, err, nbr, nage, deg, active, q, f, alpha)
                n_active += 1
                top = max(top, r + 1)
                if gridded:
                    _grid_insert(geom, shape, head, links, w, r)
        # x
        if lazy:
            scale -= beta * scale
            if scale < 1e-150:  # fold the factor in before it underflows
                for i in range(top):
                    err[i] *= scale
                scale = 1.0
        else:
            for i in range(top):
                err[i] -= beta * err[i]
    for i in range(top):
        err[i] *= scale
    return n_seen, nbr, nage


@njit(cache=True)
def _insert(
    w: np.ndarray,
    err: np.ndarray,
    nbr: np.ndarray,
    nage: np.ndarray,
    deg: np.ndarray,
    active: np.ndarray,
    q: int,
    f: int,
    alpha: float,
) -> tuple[int, np.ndarray, np.ndarray]:
    """Step ix: put a node halfway along edge q–f in the lowest free slot.

    Returns that slot and the neighbour lists (new arrays if they had to widen).
    """
    r = 0
    while active[r]:
        r += 1
    for k in range(w.shape[1]):
        w[r, k] = 0.5 * (w[q, k] + w[f, k])
    # Edge q–f is replaced by q–r and r–f, so the degrees of q and f are unchanged.
    _disconnect(nbr, nage, deg, q, _slot_of(nbr, deg, q, f))
    nbr, nage = _connect(nbr, nage, deg, q, r)
    nbr, nage = _connect(nbr, nage, deg, r, f)
    active[r] = True
    err[q] *= alpha
    err[f] *= alpha
    err[r] = err[q]
    return r, nbr, nage
