"""Optimal assignment of interchangeable drones to goal points (the paper's eq. 5).

Minimising the sum of squared distances is what gives straight-line transitions the CAPT
property (Turpin et al. 2014): paths do not cross, and drones starting and ending at least D
apart stay at least D/sqrt(2) apart throughout.

Small problems are solved on every pair. Large ones never build the N x M matrix: the solver
(planner.lap) runs on a sparse graph of candidate pairs and returns dual potentials; every pair
left out is then priced at once by a nearest-neighbour query in a lifted space
(``|a - b|^2 - u = |(a, sqrt(U - u)) - (b, 0)|^2 - U``), pairs with a negative reduced cost are
added, and the graph is solved again until none is left. The result is optimal for the full
problem, and its certificate says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planner.errors import InputError
from planner.lap import Unmatchable, solve_sparse

#: Problems with at most this many pairs are solved on all of them.
DENSE_PAIRS = 250_000
#: Candidate pairs per drone and per slot in the first sparse graph, and per violation found.
NEIGHBOURS = 8
#: A reduced cost above -TOLERANCE_M2 counts as non-negative (float rounding in the potentials).
TOLERANCE_M2 = 1e-6
MAX_ROUNDS = 30


@dataclass(frozen=True)
class OptimalityCertificate:
    """Dual proof that an assignment is optimal over every drone-slot pair, not only the solved ones."""

    pairs: int  # drone-slot pairs the proof covers
    edges: int  # pairs in the last solved graph
    rounds: int  # solve-then-price rounds
    worst_reduced_cost_m2: float  # min over all pairs of c - u - v
    tolerance_m2: float = TOLERANCE_M2

    @property
    def optimal(self) -> bool:
        return self.worst_reduced_cost_m2 >= -self.tolerance_m2


@dataclass(frozen=True)
class Assignment:
    goal_of_drone: np.ndarray  # (N,) index into the goals, -1 for idle drones
    reserve_of_drone: np.ndarray  # (N,) index into the reserve slots, -1 for flying drones
    cost_m2: float  # sum of squared distances to goals and reserve slots
    certificate: OptimalityCertificate

    @property
    def flying(self) -> np.ndarray:
        return self.goal_of_drone >= 0

    def targets(self, goals_m: np.ndarray, reserve_m: np.ndarray | None = None) -> np.ndarray:
        """Where each drone goes (N, 3)."""
        out = np.empty((len(self.goal_of_drone), 3))
        out[self.flying] = goals_m[self.goal_of_drone[self.flying]]
        if (~self.flying).any():
            out[~self.flying] = reserve_m[self.reserve_of_drone[~self.flying]]
        return out


@dataclass(frozen=True)
class _Problem:
    """Rows are drones, all matched; columns are slots with a position and a bonus.

    Goal columns carry a bonus of -B (B above any distance^2), so an optimum fills every goal
    before it uses a reserve slot. With ``own_only`` the reserve columns are the drones' own
    positions and a drone may only take its own.
    """

    drones_m: np.ndarray
    slots_m: np.ndarray
    bonus_m2: np.ndarray
    n_goals: int
    own_only: bool

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.drones_m), len(self.slots_m)

    @property
    def geometric(self) -> int:
        """Columns any drone may take (goals, and reserve slots unless ``own_only``)."""
        return self.n_goals if self.own_only else len(self.slots_m)

    def cost(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return ((self.drones_m[rows] - self.slots_m[cols]) ** 2).sum(1) + self.bonus_m2[cols]

    def own_edges(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.own_only:
            return np.empty(0, np.intp), np.empty(0, np.intp)
        n = len(self.drones_m)
        return np.arange(n), self.n_goals + np.arange(n)


def _problem(drones_m, goals_m, reserve_m) -> _Problem:
    n, m = len(drones_m), len(goals_m)
    if n == m:
        return _Problem(drones_m, goals_m, np.zeros(m), m, False)
    own = reserve_m is None
    slots = np.vstack([goals_m, drones_m if own else reserve_m])
    span = np.ptp(np.vstack([drones_m, slots]), axis=0)
    big = float((span**2).sum()) + 1.0
    bonus = np.concatenate([np.full(m, -big), np.zeros(len(slots) - m)])
    return _Problem(drones_m, slots, bonus, m, own)


def _unique(rows: np.ndarray, cols: np.ndarray, ncols: int) -> tuple[np.ndarray, np.ndarray]:
    key = np.unique(rows.astype(np.int64) * ncols + cols)
    return key // ncols, key % ncols


def _initial_edges(p: _Problem) -> tuple[np.ndarray, np.ndarray]:
    n, g = len(p.drones_m), p.geometric
    slots = p.slots_m[:g]
    if n * g <= DENSE_PAIRS:
        rows, cols = np.repeat(np.arange(n), g), np.tile(np.arange(g), n)
    else:
        k = min(NEIGHBOURS, g)
        _, near_slot = cKDTree(slots).query(p.drones_m, k)
        _, near_drone = cKDTree(p.drones_m).query(slots, min(NEIGHBOURS, n))
        parts_r, parts_c = [np.repeat(np.arange(n), k), near_drone.ravel()], [near_slot.ravel(), np.repeat(np.arange(g), near_drone.shape[1])]
        # Rank matchings along the axes: where the optimum is a long way from nearest neighbours
        # (a horizontal grid onto a vertical picture), sorted order along x is close to it.
        for axis in range(3):
            by_drone = np.argsort(p.drones_m[:, axis], kind="stable")
            by_slot = np.argsort(slots[:, axis], kind="stable")
            rank = np.minimum((np.arange(n) * g) // n, g - 1)
            for shift in (-2, -1, 0, 1, 2):
                parts_r.append(by_drone)
                parts_c.append(by_slot[np.clip(rank + shift, 0, g - 1)])
        rows, cols = np.concatenate(parts_r), np.concatenate(parts_c)
    own_r, own_c = p.own_edges()
    return _unique(np.concatenate([rows, own_r]), np.concatenate([cols, own_c]), len(p.slots_m))


def _price(p: _Problem, u: np.ndarray, v: np.ndarray, k: int):
    """For every geometric column its k rows of least reduced cost, and for every row its k columns.

    Returns the worst reduced cost over all pairs and those pairs: the candidates of the next
    round if the worst is negative.
    """
    g = p.geometric
    shift = p.bonus_m2[:g] - v[:g]  # reduced cost = |a - b|^2 - u + shift
    top = u.max()
    lifted_rows = cKDTree(np.column_stack([p.drones_m, np.sqrt(np.maximum(top - u, 0.0))]))
    d, near = lifted_rows.query(np.column_stack([p.slots_m[:g], np.zeros(g)]), k)
    d, near = d.reshape(g, -1), near.reshape(g, -1)
    col_reduced = d**2 - top + shift[:, None]
    low = shift.min()
    lifted_cols = cKDTree(np.column_stack([p.slots_m[:g], np.sqrt(np.maximum(shift - low, 0.0))]))
    e, near_col = lifted_cols.query(np.column_stack([p.drones_m, np.zeros(len(u))]), k)
    e, near_col = e.reshape(len(u), -1), near_col.reshape(len(u), -1)
    row_reduced = e**2 + low - u[:, None]
    worst = float(min(col_reduced[:, 0].min(), row_reduced[:, 0].min()))
    rows = np.concatenate([near.ravel(), np.repeat(np.arange(len(u)), near_col.shape[1])])
    cols = np.concatenate([np.repeat(np.arange(g), near.shape[1]), near_col.ravel()])
    return worst, rows, cols


def _solve(p: _Problem) -> tuple[np.ndarray, OptimalityCertificate]:
    n, ncols = p.shape
    rows, cols = _initial_edges(p)
    dense = n * p.geometric <= DENSE_PAIRS
    pairs = n * p.geometric + (n if p.own_only else 0)
    for rounds in range(1, MAX_ROUNDS + 1):
        cost = p.cost(rows, cols)
        try:
            col_of_row, u, v, _ = solve_sparse(rows, cols, cost, (n, ncols))
        except Unmatchable as e:  # more neighbours for the drone that could not be placed
            _, extra = cKDTree(p.slots_m[: p.geometric]).query(p.drones_m[e.row], min(8 * NEIGHBOURS, p.geometric))
            rows, cols = _unique(np.append(rows, np.full(len(extra), e.row)), np.append(cols, extra), ncols)
            continue
        if dense:
            worst = float((cost - u[rows] - v[cols]).min())
            return col_of_row, OptimalityCertificate(pairs, len(rows), rounds, worst)
        worst, near_r, near_c = _price(p, u, v, NEIGHBOURS)
        if worst >= -TOLERANCE_M2:
            return col_of_row, OptimalityCertificate(pairs, len(rows), rounds, worst)
        rows, cols = _unique(np.concatenate([rows, near_r]), np.concatenate([cols, near_c]), ncols)
    raise ArithmeticError(f"assignment did not converge in {MAX_ROUNDS} rounds (worst reduced cost {worst:.3g} m^2)")


def assign(drones_m: np.ndarray, goals_m: np.ndarray, reserve_m: np.ndarray | None = None) -> Assignment:
    """Every goal gets exactly one drone; with more drones than goals the spares go to reserve slots.

    Goals and reserve slots are matched in one problem, which keeps the CAPT property for the idle
    drones too: they are part of the optimal squared-distance matching instead of obstacles.
    Without reserve slots, spare drones stay where they are.
    """
    drones_m, goals_m = np.asarray(drones_m, float), np.asarray(goals_m, float)
    n, m = len(drones_m), len(goals_m)
    if n < m:
        raise InputError(f"{m} goal points need {m} drones but the fleet has {n}; add drones or use fewer goal points")
    if reserve_m is not None and len(reserve_m) < n - m:
        raise InputError(f"{n - m} spare drones need as many reserve slots, only {len(reserve_m)} given")
    p = _problem(drones_m, goals_m, None if reserve_m is None else np.asarray(reserve_m, float))
    col_of_row, certificate = _solve(p)
    goal_of = np.where(col_of_row < m, col_of_row, -1).astype(np.intp)
    reserve_of = np.where(col_of_row >= m, col_of_row - m, -1).astype(np.intp)
    cost = float(((drones_m - p.slots_m[col_of_row]) ** 2).sum())
    return Assignment(goal_of, reserve_of, cost, certificate)
