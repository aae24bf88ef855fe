"""Assignment: the optimum of the sum of squared distances, spares to reserve slots, and CAPT."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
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
        return min(
            sum(((drones[i] - goals[j]) ** 2).sum() for j, i in enumerate(chosen))
            for chosen in itertools.permutations(range(n), m)
        )
    columns = np.vstack([goals, reserve])
    return min(
        sum(((drones[i] - columns[c]) ** 2).sum() for i, c in enumerate(cols))
        for cols in itertools.permutations(range(len(columns)), n)
        if set(range(m)) <= set(cols)
    )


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


def test_a_position_that_is_not_a_number_is_a_clear_error():
    drones = np.arange(9.0).reshape(3, 3)
    drones[1, 2] = np.nan
    with pytest.raises(InputError, match="must all be finite"):
        assign(drones, np.arange(9.0).reshape(3, 3))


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


# --- Large problems: the sparse solver and its dual certificate --------------------------------


def dense_optimum(drones, goals, reserve=None):
    """scipy's optimum of the same problem on the full matrix (goal columns carry a bonus)."""
    if reserve is None or len(drones) == len(goals):
        cost = cdist(drones, goals, "sqeuclidean")
        r, c = linear_sum_assignment(cost.T)
        return cost.T[r, c].sum()
    cost = cdist(drones, np.vstack([goals, reserve]), "sqeuclidean")
    bonus = cost.max() * 10 + 1
    cost[:, : len(goals)] -= bonus
    r, c = linear_sum_assignment(cost)
    return cost[r, c].sum() + bonus * len(goals)


def all_reduced_costs_floor(p, u, v, block=256):
    """min over every drone-slot pair of c - u - v, by brute force in blocks of rows."""
    g = p.geometric
    worst = np.inf
    for s in range(0, len(u), block):
        c = cdist(p.drones_m[s : s + block], p.slots_m[:g], "sqeuclidean") + p.bonus_m2[:g]
        worst = min(worst, (c - u[s : s + block, None] - v[None, :g]).min())
    return worst


def instance(kind, n, rng):
    if kind == "uniform":
        return rng.uniform(0, 100, (n, 3)), rng.uniform(0, 100, (n, 3)) + [30, 0, 50]
    if kind == "clustered":
        centres = rng.uniform(0, 200, (5, 3))
        return (
            centres[rng.integers(0, 5, n)] + rng.normal(0, 1.0, (n, 3)),
            centres[rng.integers(0, 5, n)] + rng.normal(0, 1.0, (n, 3)) + [0, 0, 40],
        )
    if kind == "collinear":
        t, s = rng.uniform(0, 500, n), rng.uniform(0, 500, n)
        return np.c_[t, 2 * t, np.zeros(n)], np.c_[s, 2 * s, np.zeros(n)] + [0, 0, 0.0]
    if kind == "lattices":  # integer grids: huge numbers of equal distances and tied optima
        side = int(np.ceil(np.sqrt(n)))
        grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 2.0
        return np.c_[grid, np.zeros(n)], np.c_[grid[:, :1], np.full(n, 10.0), grid[:, 1:] + 20][rng.permutation(n)]
    if kind == "duplicates":  # many drones on the very same points
        pts = rng.uniform(0, 50, (n // 10, 3))
        return pts[rng.integers(0, len(pts), n)], rng.uniform(0, 50, (n, 3)) + [0, 0, 20]
    raise ValueError(kind)


@pytest.fixture(params=["full matrix", "sparse graph"])
def solver_path(request, monkeypatch):
    """Run a test through both ways of solving: all pairs at once, or candidate graph and pricing."""
    import planner.assignment as module

    monkeypatch.setattr(module, "DENSE_PAIRS", 10**9 if request.param == "full matrix" else 0)
    return request.param


@pytest.mark.parametrize("kind", ["uniform", "clustered", "collinear", "lattices", "duplicates"])
def test_assignment_returns_the_dense_optimum_on_hard_instances(kind, solver_path):
    rng = np.random.default_rng(len(kind))
    n = 900
    drones, goals = instance(kind, n, rng)
    a = assign(drones, goals)
    if solver_path == "sparse graph":
        assert a.certificate.edges < n * n / 4
    assert a.certificate.optimal and a.certificate.pairs == n * n
    assert np.isclose(a.cost_m2, dense_optimum(drones, goals), rtol=1e-10, atol=1e-6)
    assert sorted(a.goal_of_drone) == list(range(n))


def test_assignment_with_spares_and_reserve_slots_is_optimal(solver_path):
    rng = np.random.default_rng(7)
    drones, goals = rng.uniform(0, 120, (700, 3)), rng.uniform(0, 120, (600, 3)) + [0, 0, 40]
    reserve = drones + [0, 0, 6]
    a = assign(drones, goals, reserve)
    assert a.certificate.optimal
    assert np.isclose(a.cost_m2, dense_optimum(drones, goals, reserve), rtol=1e-10)
    assert sorted(a.goal_of_drone[a.flying]) == list(range(600))
    assert len(set(a.reserve_of_drone[~a.flying])) == 100


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 60), st.integers(0, 3), st.integers(0, 2**31))
def test_sparse_path_equals_dense_on_small_problems(m, spares, seed):
    """Every problem forced down the sparse path (candidates, pricing rounds, coarse guide)."""
    import planner.assignment as module

    rng = np.random.default_rng(seed)
    drones, goals = rng.uniform(0, 30, (m + spares, 3)), rng.uniform(0, 30, (m, 3))
    reserve = rng.uniform(0, 30, (m + spares, 3)) if spares else None
    saved = module.DENSE_PAIRS
    module.DENSE_PAIRS = 0
    try:
        a = assign(drones, goals, reserve)
    finally:
        module.DENSE_PAIRS = saved
    assert a.certificate.optimal
    expected = dense_optimum(drones, goals, reserve) if reserve is not None else brute_or_dense(drones, goals)
    assert np.isclose(a.cost_m2, expected, rtol=1e-9, atol=1e-6)


def brute_or_dense(drones, goals):
    """Spares stay put (cost 0): the cheapest choice of len(goals) drones."""
    cost = cdist(drones, goals, "sqeuclidean")
    r, c = linear_sum_assignment(cost)
    return cost[r, c].sum()


def test_the_certificate_prices_every_pair_exactly_and_rejects_a_missing_optimal_pair():
    from planner.assignment import NEIGHBOURS, TOLERANCE_M2, _price, _problem
    from planner.lap import solve_sparse

    rng = np.random.default_rng(3)
    n = 600
    drones, goals = rng.uniform(0, 80, (n, 3)), rng.uniform(0, 80, (n, 3)) + [20, 0, 30]
    p = _problem(drones, goals, None)
    rows, cols = np.repeat(np.arange(n), n), np.tile(np.arange(n), n)
    best, u, v, _ = solve_sparse(rows, cols, p.cost(rows, cols), p.shape)
    worst, _, _ = _price(p, u, v, NEIGHBOURS)
    assert worst >= -TOLERANCE_M2
    assert np.isclose(worst, all_reduced_costs_floor(p, u, v), atol=1e-6)

    # Take one optimal pair out of the graph: the solve on what is left is optimal there, but the
    # certificate over all pairs must refuse it, and the lifted search must agree with brute force.
    keep = ~((rows == 17) & (cols == best[17]))
    col_of_row, u, v, _ = solve_sparse(rows[keep], cols[keep], p.cost(rows[keep], cols[keep]), p.shape)
    assert col_of_row[17] != best[17]
    worst, _, _ = _price(p, u, v, NEIGHBOURS)
    assert worst < -TOLERANCE_M2
    assert np.isclose(worst, all_reduced_costs_floor(p, u, v), rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("n", [120, 900])
def test_the_way_back_starts_from_the_way_there_and_stays_optimal(n, solver_path):
    from planner.assignment import WarmStart

    rng = np.random.default_rng(n)
    ground, sky = rng.uniform(0, 100, (n, 3)), rng.uniform(0, 100, (n, 3)) + [0, 0, 60]
    there = assign(ground, sky)
    at = sky[there.goal_of_drone]
    back = assign(at, ground, warm=there.reversed())
    assert back.certificate.optimal
    assert np.array_equal(back.goal_of_drone, np.arange(n))  # everyone home, as the transpose says
    assert np.isclose(back.cost_m2, there.cost_m2)
    # A wrong start only costs time: the answer is still the optimum.
    bad = WarmStart(rng.permutation(n), rng.normal(0, 1e3, n))
    assert np.isclose(assign(at, ground, warm=bad).cost_m2, back.cost_m2, rtol=1e-12)
