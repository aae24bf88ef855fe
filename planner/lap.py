"""Exact linear assignment on a sparse graph, with the dual potentials that prove it optimal.

A shortest-augmenting-path solver (Jonker-Volgenant family: greedy tight matches, then one
Dijkstra per free row) compiled with numba, started from an epsilon-scaling auction (Bertsekas)
that does most of the matching fast. Rows must all be matched; columns may stay free.
Unlike scipy's solvers it returns the duals ``u`` (rows) and ``v`` (columns): reduced costs
``c - u - v`` are >= 0 on every edge, 0 on matched edges, and ``v`` is 0 on free columns and
<= 0 elsewhere. With those, optimality over pairs that were never in the graph can be checked
afterwards (planner.assignment prices them geometrically).
"""

from __future__ import annotations

import heapq

import numpy as np
from numba import njit

#: Final auction epsilon of the warm start, relative to the spread of the edge costs.
WARM_EPSILON = 1e-7


@njit(cache=True)
def _solve(indptr, indices, cost, ncols, u, v, col_of_row, row_of_col):  # pragma: no cover - compiled
    nrows = len(indptr) - 1
    inf = np.inf
    dist = np.full(ncols, inf)
    pred = np.full(ncols, -1, np.int64)
    done = np.zeros(ncols, np.bool_)
    touched = np.empty(ncols, np.int64)
    final = np.empty(ncols, np.int64)
    for i in range(nrows):  # dual-feasible start; matches that are not tight are undone
        best = inf
        for e in range(indptr[i], indptr[i + 1]):
            best = min(best, cost[e] - v[indices[e]])
        u[i] = best
        j = col_of_row[i]
        if j >= 0:
            tight = False
            for e in range(indptr[i], indptr[i + 1]):
                if indices[e] == j and cost[e] - v[j] - best <= 0.0:
                    tight = True
            if not tight:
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
        for t in range(nt):
            j = touched[t]
            dist[j] = inf
            pred[j] = -1
            done[j] = False
    return explored


@njit(cache=True)
def _auction(indptr, indices, cost, ncols, eps_start, eps_final, price, col_of_row, row_of_col):  # pragma: no cover - compiled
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


class Unmatchable(ArithmeticError):
    """A row has no augmenting path: the graph has no matching that covers every row."""

    def __init__(self, row: int):
        super().__init__(f"row {row} cannot be matched")
        self.row = row


def solve_sparse(rows: np.ndarray, cols: np.ndarray, cost: np.ndarray, shape: tuple[int, int], v0: np.ndarray | None = None,
                 slack: float = np.inf, match0: np.ndarray | None = None):
    """Minimum-cost matching of every row on the edges ``(rows[e], cols[e])``.

    ``v0``, column duals of a similar problem (the same one with fewer edges), makes a warm start;
    ``slack`` is how far they are from feasible (the most negative reduced cost) and ``match0``
    (column of each row) its matching, kept where it still satisfies the optimality conditions.

    Returns ``(col_of_row, u, v, explored)``; ``explored`` counts columns settled by the
    augmenting searches (a measure of the work done). Raises Unmatchable if no matching covers
    every row. Edges must be unique; sorted by row then column saves a sort.
    """
    nrows, ncols = shape
    key = rows.astype(np.int64) * ncols + cols
    if not (key[1:] > key[:-1]).all():
        order = np.argsort(key, kind="stable")
        rows, cols, cost = rows[order], cols[order], cost[order]
    cols, cost = np.ascontiguousarray(cols, dtype=np.int64), np.ascontiguousarray(cost, dtype=np.float64)
    indptr = np.searchsorted(rows, np.arange(nrows + 1)).astype(np.int64)
    u, v = np.zeros(nrows), np.zeros(ncols)
    col_of_row = np.full(nrows, -1, np.int64)
    row_of_col = np.full(ncols, -1, np.int64)
    spread = max(np.ptp(cost), 1.0)
    starts = [(np.zeros(ncols), np.inf, None)] if v0 is None else [(-v0, slack, match0), (np.zeros(ncols), np.inf, None)]
    for price, eps, match in starts:
        col_of_row[:] = -1
        row_of_col[:] = -1
        if match is not None and len(match) == nrows and (match >= 0).all() and len(np.unique(match)) == nrows:
            col_of_row[:] = match
            row_of_col[match] = np.arange(nrows)
        if not _auction(indptr, cols, cost, ncols, eps, WARM_EPSILON * spread, price, col_of_row, row_of_col):
            continue
        v = -price
        explored = _solve(indptr, cols, cost, ncols, u, v, col_of_row, row_of_col)
        # The certificate needs v = 0 on free columns; a warm start may break that: start cold.
        if explored >= 0 and (v[row_of_col < 0] >= 0).all():
            return col_of_row, u, v, explored
        break
    u, v = np.zeros(nrows), np.zeros(ncols)
    col_of_row[:] = -1
    row_of_col[:] = -1
    explored = _solve(indptr, cols, cost, ncols, u, v, col_of_row, row_of_col)
    if explored < 0:
        raise Unmatchable(-1 - explored)
    return col_of_row, u, v, explored
