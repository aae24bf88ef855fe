"""Optimal assignment of interchangeable drones to goal points (the paper's eq. 5).

Minimising the sum of squared distances is what gives straight-line transitions the CAPT
property (Turpin et al. 2014): paths do not cross, and drones starting and ending at least D
apart stay at least D/sqrt(2) apart throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ot
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from planner.errors import InputError


@dataclass(frozen=True)
class Assignment:
    goal_of_drone: np.ndarray  # (N,) index into the goals, -1 for idle drones
    reserve_of_drone: np.ndarray  # (N,) index into the reserve slots, -1 for flying drones
    cost_m2: float  # sum of squared distances to goals and reserve slots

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


def squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cdist(a, b, "sqeuclidean")


def _transport(cost: np.ndarray, row_mass: np.ndarray, col_mass: np.ndarray) -> np.ndarray:
    """Column matched to each row of an integral transportation problem, by network simplex.

    For squared-distance costs between geometric point sets, network simplex (POT's ``emd``) is
    fast where Hungarian-type solvers crawl: a horizontal ground grid matched to a vertical picture
    has a huge set of tied optima, and ``linear_sum_assignment`` takes 4.5 s at 1,588 drones
    against 0.4 s here. Same optimum; scipy remains the fallback if the simplex stops early.
    """
    plan, log = ot.emd(row_mass, col_mass, cost, numItermax=1_000_000_000, log=True)
    if log.get("warning"):
        raise ArithmeticError(log["warning"])
    return np.argmax(plan, axis=1)


def assign(drones_m: np.ndarray, goals_m: np.ndarray, reserve_m: np.ndarray | None = None) -> Assignment:
    """Every goal gets exactly one drone; with more drones than goals the spares go to reserve slots.

    Goals and reserve slots are matched in one problem, which keeps the CAPT property for the idle
    drones too: they are part of the optimal squared-distance matching instead of obstacles.
    Without reserve slots, spare drones stay where they are.
    """
    n, m = len(drones_m), len(goals_m)
    if n < m:
        raise InputError(f"{m} goal points need {m} drones but the fleet has {n}; add drones or use fewer goal points")
    if reserve_m is not None and len(reserve_m) < n - m:
        raise InputError(f"{n - m} spare drones need as many reserve slots, only {len(reserve_m)} given")
    spares = n > m
    columns = goals_m if not spares else np.vstack([goals_m, reserve_m if reserve_m is not None else drones_m])
    cost = squared_distances(drones_m, columns)
    if not spares:
        col_of_row = _solve(cost, np.ones(n), np.ones(m))
    else:
        # One extra row soaks up the reserve slots nobody needs; it may not take a goal.
        k = len(columns) - m
        if reserve_m is None:  # spares may only "reserve" their own position
            cost[:, m:] = np.where(np.eye(n, dtype=bool), 0.0, cost.max() * 4 + 1e6)
        dummy = np.concatenate([np.full(m, cost.max() * 4 + 1e6), np.zeros(k)])
        full = np.vstack([cost, dummy])
        col_of_row = _solve(full, np.concatenate([np.ones(n), [float(k - (n - m))]]), np.ones(m + k))[:n]
    goal_of = np.where(col_of_row < m, col_of_row, -1)
    reserve_of = np.where(col_of_row >= m, col_of_row - m, -1)
    return Assignment(goal_of.astype(np.intp), reserve_of.astype(np.intp), float(cost[np.arange(n), col_of_row].sum()))


def _solve(cost: np.ndarray, row_mass: np.ndarray, col_mass: np.ndarray) -> np.ndarray:
    try:
        return _transport(cost, row_mass, col_mass)
    except ArithmeticError:
        if cost.shape[0] != cost.shape[1] or not np.all(row_mass == 1):
            raise
        rows, cols = linear_sum_assignment(cost)
        out = np.empty(len(rows), dtype=np.intp)
        out[rows] = cols
        return out
