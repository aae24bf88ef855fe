"""Exact linear assignment, on a sparse graph or a full matrix, with the dual potentials that prove
it optimal.

A shortest-augmenting-path solver (Jonker-Volgenant family: greedy tight matches, then one
Dijkstra per free row) compiled with numba, started from an epsilon-scaling auction (Bertsekas)
that does most of the matching fast. Rows must all be matched; columns may stay free.
Unlike scipy's solvers it returns the duals ``u`` (rows) and ``v`` (columns): reduced costs
``c - u - v`` are >= 0 on every edge (to within 1e-13 of the cost spread), 0 on matched edges,
and ``v`` is 0 on free columns and <= 0 elsewhere. With those, optimality over pairs that were never in the graph can be checked
afterwards (planner.assignment prices them geometrically).
"""

from __future__ import annotations

import heapq

import numpy as np

from planner.kernels import Kernels

#: Final auction epsilon of the warm start, relative to the spread of the edge costs: on a full
#: matrix the augmenting searches are cheap (no heap) and can take over earlier.
WARM_EPSILON = 1e-7
DENSE_EPSILON = 1e-4
#: A warm match this close to tight (relative to the spread) is kept as tight: it costs the
#: optimum at most N x TIGHT x spread, far below the certificate's tolerance.
TIGHT = 1e-13


def _augment(r0, sink, dmin, nf, final, dist, pred, u, v, col_of_row, row_of_col):
    """Dual update over the columns a search settled, then flip the path from row r0 to sink."""
    u[r0] += dmin
    for t in range(nf - 1):
        j = final[t]
        u[row_of_col[j]] += dmin - dist[j]
        v[j] += dist[j] - dmin
    j = sink
    while True:
        i = pred[j]
        nj = col_of_row[i]
        col_of_row[i] = j
        row_of_col[j] = i
        if i == r0:
            break
        j = nj


def _solve(indptr, indices, cost, ncols, u, v, col_of_row, row_of_col, tol):
    nrows = len(indptr) - 1
    inf = np.inf
    dist = np.full(ncols, inf)
    pred = np.full(ncols, -1, np.int64)
    done = np.zeros(ncols, np.bool_)
    touched = np.empty(ncols, np.int64)
    final = np.empty(ncols, np.int64)
    for i in range(nrows):  # dual-feasible start; matches more than tol from tight are undone
        best = inf
        mine = inf
        j = col_of_row[i]
        for e in range(indptr[i], indptr[i + 1]):
            best = min(best, cost[e] - v[indices[e]])
            if indices[e] == j:
                mine = cost[e] - v[j]
        if j >= 0 and mine <= best + tol:
            u[i] = mine
        else:
            u[i] = best
            if j >= 0:
                col_of_row[i] = -1
                row_of_col[j] = -1
    for i in range(nrows):  # a free row whose best column is free takes it
        if col_of_row[i] >= 0:
            continue
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            if row_of_col[j] < 0 and cost[e] - v[j] - u[i] <= 0.0:
                col_of_row[i] = j
                row_of_col[j] = i
                break
    explored = 0
    for r0 in range(nrows):
        if col_of_row[r0] >= 0:
            continue
        nt = 0
        nf = 0
        heap = [(0.0, np.int64(-1))]
        heap.pop()
        i = r0
        di = 0.0
        sink = -1
        dmin = 0.0
        while True:
            ui = u[i]
            for e in range(indptr[i], indptr[i + 1]):
                j = indices[e]
                if done[j]:
                    continue
                nd = di + cost[e] - ui - v[j]
                if nd < dist[j]:
                    if dist[j] == inf:
                        touched[nt] = j
                        nt += 1
                    dist[j] = nd
                    pred[j] = i
                    heapq.heappush(heap, (nd, j))
            j = -1
            while len(heap) > 0:
                dj, jj = heapq.heappop(heap)
                if not done[jj] and dj == dist[jj]:
                    j = jj
                    break
            if j < 0:
                for t in range(nt):
                    jj = touched[t]
                    dist[jj] = inf
                    pred[jj] = -1
                    done[jj] = False
                return -1 - r0
            done[j] = True
            final[nf] = j
            nf += 1
            if row_of_col[j] < 0:
                sink = j
                dmin = dist[j]
                break
            i = row_of_col[j]
            di = dist[j]
        explored += nf
        _augment(r0, sink, dmin, nf, final, dist, pred, u, v, col_of_row, row_of_col)
        for t in range(nt):
            j = touched[t]
            dist[j] = inf
            pred[j] = -1
            done[j] = False
    return explored


def _auction(indptr, indices, cost, ncols, eps_start, eps_final, price, col_of_row, row_of_col):
    """Forward auction with epsilon scaling (Bertsekas): a fast warm start of matches and prices.

    Matches given on entry are kept while they satisfy epsilon-complementary slackness, at the
    start of every phase: a warm start from a previous solve rebids only where it changed.
    Returns False if a phase runs out of its bid budget (no perfect matching, or a price war).
    """
    nrows = len(indptr) - 1
    lo = np.inf
    hi = -np.inf
    for e in range(len(cost)):
        lo = min(lo, cost[e])
        hi = max(hi, cost[e])
    eps = max(min((hi - lo) / 8.0, eps_start), eps_final)
    free = np.empty(nrows, np.int64)
    while True:
        nfree = 0
        for i in range(nrows - 1, -1, -1):
            j = col_of_row[i]
            if j >= 0:
                best = -np.inf
                mine = -np.inf
                for e in range(indptr[i], indptr[i + 1]):
                    w = -cost[e] - price[indices[e]]
                    best = max(best, w)
                    if indices[e] == j:
                        mine = w
                if mine >= best - eps:
                    continue
                col_of_row[i] = -1
                row_of_col[j] = -1
            free[nfree] = i
            nfree += 1
        budget = 400 * nrows + 1000
        while nfree > 0:
            budget -= 1
            if budget < 0:
                return False
            nfree -= 1
            i = free[nfree]
            w1 = -np.inf
            w2 = -np.inf
            j1 = -1
            for e in range(indptr[i], indptr[i + 1]):
                w = -cost[e] - price[indices[e]]
                if w > w2:
                    if w > w1:
                        w2 = w1
                        w1 = w
                        j1 = indices[e]
                    else:
                        w2 = w
            if j1 < 0:
                return False
            if w2 == -np.inf:
                w2 = w1
            price[j1] += w1 - w2 + eps
            k = row_of_col[j1]
            row_of_col[j1] = i
            col_of_row[i] = j1
            if k >= 0:
                col_of_row[k] = -1
                free[nfree] = k
                nfree += 1
        if eps <= eps_final:
            return True
        eps = max(eps / 6.0, eps_final)


def _dense_solve(cost, u, v, col_of_row, row_of_col, tol):
    """``_solve`` on a full matrix (inf where a pair is not allowed): each search step relaxes the
    unsettled columns and picks the nearest in one scan, with no heap."""
    n, m = cost.shape
    inf = np.inf
    for i in range(n):
        best = inf
        for j in range(m):
            best = min(best, cost[i, j] - v[j])
        j = col_of_row[i]
        if j >= 0 and cost[i, j] - v[j] <= best + tol:
            u[i] = cost[i, j] - v[j]
        else:
            u[i] = best
            if j >= 0:
                col_of_row[i] = -1
                row_of_col[j] = -1
    for i in range(n):
        if col_of_row[i] >= 0:
            continue
        for j in range(m):
            if row_of_col[j] < 0 and cost[i, j] - v[j] - u[i] <= 0.0:
                col_of_row[i] = j
                row_of_col[j] = i
                break
    dist = np.empty(m)
    pred = np.empty(m, np.int64)
    todo = np.empty(m, np.int64)
    final = np.empty(m, np.int64)
    explored = 0
    for r0 in range(n):
        if col_of_row[r0] >= 0:
            continue
        for j in range(m):
            dist[j] = inf
            todo[j] = j
        ntodo = m
        nf = 0
        i = r0
        di = 0.0
        while True:
            ui = u[i]
            kbest = -1
            dbest = inf
            for k in range(ntodo):
                j = todo[k]
                nd = di + cost[i, j] - ui - v[j]
                if nd < dist[j]:
                    dist[j] = nd
                    pred[j] = i
                if dist[j] < dbest:
                    dbest = dist[j]
                    kbest = k
            if kbest < 0:
                return -1 - r0
            j = todo[kbest]
            ntodo -= 1
            todo[kbest] = todo[ntodo]
            final[nf] = j
            nf += 1
            if row_of_col[j] < 0:
                break
            i = row_of_col[j]
            di = dist[j]
        explored += nf
        _augment(r0, j, dist[j], nf, final, dist, pred, u, v, col_of_row, row_of_col)
    return explored


def _dense_auction(cost, eps_start, eps_final, spread, price, col_of_row, row_of_col):
    """``_auction`` on a full matrix (rows contiguous: the bids are cheaper than through an index)."""
    n, m = cost.shape
    eps = max(min(spread / 8.0, eps_start), eps_final)
    free = np.empty(n, np.int64)
    while True:
        nfree = 0
        for i in range(n - 1, -1, -1):
            j = col_of_row[i]
            if j >= 0:
                best = -np.inf
                for jj in range(m):
                    best = max(best, -cost[i, jj] - price[jj])
                if -cost[i, j] - price[j] >= best - eps:
                    continue
                col_of_row[i] = -1
                row_of_col[j] = -1
            free[nfree] = i
            nfree += 1
        budget = 400 * n + 1000
        while nfree > 0:
            budget -= 1
            if budget < 0:
                return False
            nfree -= 1
            i = free[nfree]
            w1 = -np.inf
            w2 = -np.inf
            j1 = -1
            for j in range(m):
                w = -cost[i, j] - price[j]
                if w > w2:
                    if w > w1:
                        w2 = w1
                        w1 = w
                        j1 = j
                    else:
                        w2 = w
            if j1 < 0:
                return False
            if w2 == -np.inf:
                w2 = w1
            price[j1] += w1 - w2 + eps
            k = row_of_col[j1]
            row_of_col[j1] = i
            col_of_row[i] = j1
            if k >= 0:
                col_of_row[k] = -1
                free[nfree] = k
                nfree += 1
        if eps <= eps_final:
            return True
        eps = max(eps / 6.0, eps_final)


def _finite_spread(cost):
    lo, hi = np.inf, -np.inf
    for c in cost.ravel():
        if c < np.inf:
            lo, hi = min(lo, c), max(hi, c)
    return hi - lo if hi >= lo else 0.0


def _worst_reduced_cost(cost, u, v):
    """min over every pair of ``cost - u - v``: >= 0 (to rounding) proves the matching optimal."""
    worst = np.inf
    for i in range(cost.shape[0]):
        for j in range(cost.shape[1]):
            worst = min(worst, cost[i, j] - u[i] - v[j])
    return worst


KERNELS = Kernels(
    globals(),
    _augment={},
    _solve={},
    _auction={},
    _dense_solve={},
    _dense_auction={},
    _finite_spread={},
    _worst_reduced_cost={},
)


def worst_reduced_cost(cost: np.ndarray, u: np.ndarray, v: np.ndarray) -> float:
    """min over every pair of ``cost - u - v``: >= 0 (to rounding) proves the matching optimal."""
    KERNELS.for_work(cost.size)
    return _worst_reduced_cost(cost, u, v)


class Unmatchable(ArithmeticError):
    """A row has no augmenting path: the graph has no matching that covers every row."""

    def __init__(self, row: int):
        super().__init__(f"row {row} cannot be matched")
        self.row = row


def solve_sparse(
    rows: np.ndarray,
    cols: np.ndarray,
    cost: np.ndarray,
    shape: tuple[int, int],
    v0: np.ndarray | None = None,
    slack: float = np.inf,
    match0: np.ndarray | None = None,
):
    """Minimum-cost matching of every row on the edges ``(rows[e], cols[e])``.

    ``v0``, column duals of a similar problem (the same one with fewer edges), makes a warm start;
    ``slack`` is how far they are from feasible (the most negative reduced cost) and ``match0``
    (column of each row) its matching, kept where it still satisfies the optimality conditions.

    Returns ``(col_of_row, u, v, explored)``; ``explored`` counts columns settled by the
    augmenting searches (a measure of the work done). Raises Unmatchable if no matching covers
    every row. Edges must be unique; sorted by row then column saves a sort.
    """
    nrows, ncols = shape
    KERNELS.for_work(len(cols))
    key = rows.astype(np.int64) * ncols + cols
    if not (key[1:] > key[:-1]).all():
        order = np.argsort(key, kind="stable")
        rows, cols, cost = rows[order], cols[order], cost[order]
    cols, cost = np.ascontiguousarray(cols, dtype=np.int64), np.ascontiguousarray(cost, dtype=np.float64)
    indptr = np.searchsorted(rows, np.arange(nrows + 1)).astype(np.int64)
    spread = max(np.ptp(cost), 1.0)
    return _matching(
        lambda eps, price, col_of_row, row_of_col: _auction(
            indptr, cols, cost, ncols, eps, WARM_EPSILON * spread, price, col_of_row, row_of_col
        ),
        lambda u, v, col_of_row, row_of_col: _solve(
            indptr, cols, cost, ncols, u, v, col_of_row, row_of_col, TIGHT * spread
        ),
        shape,
        v0,
        slack,
        match0,
    )


def solve_dense(
    cost: np.ndarray, v0: np.ndarray | None = None, slack: float = np.inf, match0: np.ndarray | None = None
):
    """``solve_sparse`` on a full (N, M) cost matrix, N <= M; ``inf`` marks a pair not allowed."""
    cost = np.ascontiguousarray(cost, dtype=np.float64)
    KERNELS.for_work(cost.size)
    spread = max(_finite_spread(cost), 1.0)
    return _matching(
        lambda eps, price, col_of_row, row_of_col: _dense_auction(
            cost, eps, DENSE_EPSILON * spread, spread, price, col_of_row, row_of_col
        ),
        lambda u, v, col_of_row, row_of_col: _dense_solve(cost, u, v, col_of_row, row_of_col, TIGHT * spread),
        cost.shape,
        v0,
        slack,
        match0,
    )


def _matching(auction, solve, shape, v0, slack, match0):
    """Auction warm start (from ``v0`` and ``match0`` if given, else cold), then shortest
    augmenting paths; a cold solve if the auction stalls or leaves a free column priced."""
    nrows, ncols = shape
    u = np.zeros(nrows)
    col_of_row = np.full(nrows, -1, np.int64)
    row_of_col = np.full(ncols, -1, np.int64)
    starts = (
        [(np.zeros(ncols), np.inf, None)] if v0 is None else [(-v0, slack, match0), (np.zeros(ncols), np.inf, None)]
    )
    for price, eps, match in starts:
        col_of_row[:] = -1
        row_of_col[:] = -1
        if match is not None and len(match) == nrows and (match >= 0).all() and len(np.unique(match)) == nrows:
            col_of_row[:] = match
            row_of_col[match] = np.arange(nrows)
        if not auction(eps, price, col_of_row, row_of_col):
            continue
        v = -price
        explored = solve(u, v, col_of_row, row_of_col)
        # The certificate needs v = 0 on free columns; a warm start may break that: start cold.
        if explored >= 0 and (v[row_of_col < 0] >= 0).all():
            return col_of_row, u, v, explored
        break
    u, v = np.zeros(nrows), np.zeros(ncols)
    col_of_row[:] = -1
    row_of_col[:] = -1
    explored = solve(u, v, col_of_row, row_of_col)
    if explored < 0:
        raise Unmatchable(-1 - explored)
    return col_of_row, u, v, explored
