"""Assignment: the optimum of the sum of squared distances, spares to reserve slots, and CAPT."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import min_weight_full_bipartite_matching
from scipy.spatial.distance import cdist

from planner.assignment import assign
from planner.errors import InputError
from planner.limits import Limits
from planner.separation import certify_stages
from planner.transition import line

coords = st.floats(min_value=-50, max_value=50, allow_nan=False)


def brute_force(drones, goals, reserve=None):
    """Cheapest way to fill every goal (spares to reserve slots, or staying put), by enumeration."""
    n, m = len(drones), len(goals)
    if reserve is None:
        return min(sum(((drones[i] - goals[j]) ** 2).sum() for j, i in enumerate(chosen))
                   for chosen in itertools.permutations(range(n), m))
    columns = np.vstack([goals, reserve])
    return min(sum(((drones[i] - columns[c]) ** 2).sum() for i, c in enumerate(cols))
               for cols in itertools.permutations(range(len(columns)), n) if set(range(m)) <= set(cols))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5), st.integers(0, 2), st.data())
def test_assignment_equals_brute_force(m, spares, data):
    n = m + spares
    drones = np.array(data.draw(st.lists(st.tuples(coords, coords, coords), min_size=n, max_size=n)))
    goals = np.array(data.draw(st.lists(st.tuples(coords, coords, coords), min_size=m, max_size=m)))
    a = assign(drones, goals)
    assert np.isclose(a.cost_m2, brute_force(drones, goals), rtol=1e-9, atol=1e-6)
    assert sorted(a.goal_of_drone[a.flying]) == list(range(m))


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 3), st.integers(1, 2), st.data())
def test_assignment_with_reserve_equals_brute_force(m, spares, data):
    n = m + spares
    drones = np.array(data.draw(st.lists(st.tuples(coords, coords, coords), min_size=n, max_size=n)))
    goals = np.array(data.draw(st.lists(st.tuples(coords, coords, coords), min_size=m, max_size=m)))
    reserve = np.array(data.draw(st.lists(st.tuples(coords, coords, coords), min_size=n, max_size=n)))
    a = assign(drones, goals, reserve)
    assert np.isclose(a.cost_m2, brute_force(drones, goals, reserve), rtol=1e-9, atol=1e-6)
    targets = a.targets(goals, reserve)
    assert np.isclose(((targets - drones) ** 2).sum(), a.cost_m2)
    # Every goal is filled once, and no reserve slot twice.
    assert sorted(a.goal_of_drone[a.flying]) == list(range(m))
    used = a.reserve_of_drone[~a.flying]
    assert len(set(used)) == len(used) == spares


@pytest.mark.parametrize("n", [50, 200])
def test_assignment_matches_an_independent_solver(n):
    rng = np.random.default_rng(n)
    drones, goals = rng.uniform(0, 80, (n, 3)), rng.uniform(0, 80, (n, 3)) + [0, 0, 30]
    cost = cdist(drones, goals, "sqeuclidean")
    rows, cols = min_weight_full_bipartite_matching(csr_matrix(cost + 1.0))
    assert np.isclose(assign(drones, goals).cost_m2, cost[rows, cols].sum(), rtol=1e-12)


def test_more_goals_than_drones_is_a_clear_error():
    with pytest.raises(InputError, match="need 5 drones but the fleet has 3"):
        assign(np.zeros((3, 3)), np.arange(15.0).reshape(5, 3))


def spaced_points(rng, n, spacing):
    """n points on a jittered lattice, at least ``spacing`` apart."""
    side = int(np.ceil(n ** (1 / 3))) + 1
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3), -1).reshape(-1, 3)[:n] * spacing * 2.0
    return grid + rng.uniform(-spacing / 2, spacing / 2, grid.shape)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 40), st.integers(0, 10_000))
def test_capt_separation_holds_for_optimal_straight_lines(n, seed):
    """Starts and goals D apart stay at least D/sqrt(2) apart (Turpin et al.): assignment and certificate agree."""
    rng = np.random.default_rng(seed)
    d = 2.0
    start = spaced_points(rng, n, d)
    goal = spaced_points(rng, n, d) + rng.uniform(-10, 10, 3)
    for pts in (start, goal):
        diff = cdist(pts, pts) + np.eye(n) * 1e9
        assert diff.min() >= d
    a = assign(start, goal)
    stage = line("t", start, a.targets(goal), Limits())
    report = certify_stages([stage], d / np.sqrt(2))
    assert report.ok, report.min_distance_m
