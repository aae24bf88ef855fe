"""Optimal assignment of interchangeable drones to goal points (the paper's eq. 5).

Minimising the sum of squared distances is what gives straight-line transitions the CAPT
property (Turpin et al. 2014): paths do not cross, and drones starting and ending at least D
apart stay at least D/sqrt(2) apart throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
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


def assign(drones_m: np.ndarray, goals_m: np.ndarray, reserve_m: np.ndarray | None = None) -> Assignment:
    """Every goal gets exactly one drone; with more drones than goals the spares go to reserve slots.

    Goals and reserve slots are matched in one problem, which keeps the CAPT property for the idle
    drones too: they are part of the optimal squared-distance matching instead of obstacles.
    Without reserve slots, spare drones stay where they are.
    """
    n, m = len(drones_m), len(goals_m)
    if n < m:
        raise InputError(f"{m} goal points need {m} drones but the fleet has {n}; add drones or use fewer goal points")
    goal_cost = squared_distances(drones_m, goals_m)
    if n == m or reserve_m is None:
        rows, cols = linear_sum_assignment(goal_cost)
        goal_of = np.full(n, -1, dtype=np.intp)
        goal_of[rows] = cols
        reserve_of = np.where(goal_of < 0, np.arange(n), -1)
        return Assignment(goal_of, reserve_of, float(goal_cost[rows, cols].sum()))
    if len(reserve_m) < n - m:
        raise InputError(f"{n - m} spare drones need as many reserve slots, only {len(reserve_m)} given")
    reserve_cost = squared_distances(drones_m, reserve_m)
    # A bonus larger than any cost difference forces every goal column to be used.
    bonus = 1.0 + goal_cost.max() + reserve_cost.max()
    rows, cols = linear_sum_assignment(np.hstack([goal_cost - bonus, reserve_cost]))
    goal_of = np.full(n, -1, dtype=np.intp)
    reserve_of = np.full(n, -1, dtype=np.intp)
    is_goal = cols < m
    goal_of[rows[is_goal]] = cols[is_goal]
    reserve_of[rows[~is_goal]] = cols[~is_goal] - m
    cost = goal_cost[rows[is_goal], cols[is_goal]].sum() + reserve_cost[rows[~is_goal], cols[~is_goal] - m].sum()
    return Assignment(goal_of, reserve_of, float(cost))
