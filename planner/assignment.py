"""Optimal assignment of interchangeable drones to goal points (the paper's eq. 5).

Minimising the sum of squared distances is what gives straight-line transitions the CAPT
property (Turpin et al. 2014): paths do not cross, and drones starting and ending at least D
apart stay at least D/sqrt(2) apart throughout.

Small problems are solved on every pair. Large ones never build the N x M matrix: the solver
(planner.lap) runs on a sparse graph of candidate pairs and returns dual potentials; every pair
left out is then priced at once by a nearest-neighbour query in a lifted space
(``|a - b|^2 - u = |(a, sqrt(U - u)) - (b, 0)|^2 - U``), pairs with a negative reduced cost are
added, and the graph is solved again until none is left (between full pricings the pairs a swap
with a neighbour would make are priced first: cheap, and they hold most violations early on).
The first graph is guided by a coarse problem (a sample of the drones, solved the same way).
The result is optimal for the full problem, and its certificate says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner import neighbours
from planner.errors import InputError
from planner.lap import solve_dense, solve_sparse, worst_reduced_cost

#: Problems with at most this many pairs are solved on all of them.
DENSE_PAIRS = 1_100_000
#: Candidate pairs per drone and per slot in the first sparse graph, and per violation found.
NEIGHBOURS = 8
#: A reduced cost above -TOLERANCE_M2 counts as non-negative (float rounding in the potentials).
TOLERANCE_M2 = 1e-6
MAX_ROUNDS = 100
#: The coarse problem that guides the first sparse graph has 1/COARSE_FACTOR of the drones.
COARSE_FACTOR = 8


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
class WarmStart:
    """A matching and column duals believed (near) optimal for a problem, to start its solve from.

    Only speed depends on it: the result is solved and certified as without it.
    """

    col_of_row: np.ndarray  # (N,) slot of each drone
    slot_dual_m2: np.ndarray  # (K,) column potentials


@dataclass(frozen=True)
class Assignment:
    goal_of_drone: np.ndarray  # (N,) index into the goals, -1 for idle drones
    reserve_of_drone: np.ndarray  # (N,) index into the reserve slots, -1 for flying drones
    cost_m2: float  # sum of squared distances to goals and reserve slots
    certificate: OptimalityCertificate
    drone_dual_m2: np.ndarray  # (N,) the potentials that prove it optimal
    slot_dual_m2: np.ndarray

    def reversed(self) -> WarmStart | None:
        """Start for the way back (every drone from its goal to where it came from, in drone
        order): with as many goals as drones that problem is this one transposed, so drone i back
        to start i is optimal and the duals swap sides."""
        n = len(self.goal_of_drone)
        if not self.flying.all() or len(self.slot_dual_m2) != n:
            return None
        return WarmStart(np.arange(n), self.drone_dual_m2.copy())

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

    @cached_property
    def drone_tree(self):
        return neighbours.tree(self.drones_m)

    @cached_property
    def slot_tree(self):
        """Of the geometric columns."""
        return neighbours.tree(self.slots_m[: self.geometric])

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
    """Distinct pairs, sorted by row then column."""
    key = np.sort(rows.astype(np.int64) * ncols + cols)
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    return key // ncols, key % ncols


def _dense_matrix(p: _Problem) -> np.ndarray:
    """Every pair's cost (inf for the reserve slots a drone may not take)."""
    g = p.geometric
    diff = p.drones_m[:, None, :] - p.slots_m[None, :g, :]
    cost = np.einsum("ijk,ijk->ij", diff, diff)
    if p.bonus_m2.any():
        cost += p.bonus_m2[:g]
    if not p.own_only:
        return cost
    own_r, own_c = p.own_edges()
    full = np.full(p.shape, np.inf)
    full[:, :g] = cost
    full[own_r, own_c] = p.cost(own_r, own_c)
    return full


def _sparse_edges(p: _Problem, guided: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The first candidate graph: nearest neighbours both ways, where a coarse optimum leads, and
    a matching of every drone (so the graph always has one)."""
    n, g = len(p.drones_m), p.geometric
    slots = p.slots_m[:g]
    k, kd = min(NEIGHBOURS, g), min(NEIGHBOURS, n)
    _, near_slot = p.slot_tree.query(p.drones_m, k)
    _, near_drone = p.drone_tree.query(slots, kd)
    rows = [np.repeat(np.arange(n), k), near_drone.ravel()]
    cols = [near_slot.ravel(), np.repeat(np.arange(g), kd)]
    if not p.own_only:
        if guided and n >= 4 * COARSE_FACTOR:
            guided_r, guided_c = _guided_edges(p, min(3 * k, g))
            rows.append(guided_r)
            cols.append(guided_c)
        # Drones and slots in order along x: a matching of every drone, and close to the optimum
        # where only x matters (a horizontal grid onto a vertical picture).
        rows.append(np.argsort(p.drones_m[:, 0], kind="stable"))
        cols.append(np.argsort(slots[:, 0], kind="stable")[(np.arange(n) * g) // n])
    own_r, own_c = p.own_edges()
    return _unique(np.concatenate(rows + [own_r]), np.concatenate(cols + [own_c]), len(p.slots_m))


def _guided_edges(p: _Problem, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs near where a coarse optimum sends each drone (and each slot's likely drone).

    The optimum can be far from nearest neighbours (a horizontal ground grid onto a vertical
    picture). A random sample of the drones and slots, solved by this same method, shows how the
    formation moves; every drone is then paired with the slots around where its nearest sampled
    drone's move would take it.
    """
    n, g = len(p.drones_m), p.geometric
    rng = np.random.default_rng(0)
    few = max(n // COARSE_FACTOR, 1)
    sub_rows = np.sort(rng.choice(n, few, replace=False))
    sub_cols = np.sort(rng.choice(g, min(g, -(-few * g // n)), replace=False))
    sub = _Problem(
        p.drones_m[sub_rows], p.slots_m[sub_cols], p.bonus_m2[sub_cols], int((sub_cols < p.n_goals).sum()), False
    )
    col_of_sub = _solve(sub)[0]
    move = sub.slots_m[col_of_sub] - sub.drones_m
    _, nearest = neighbours.tree(sub.drones_m, len(p.drones_m)).query(p.drones_m)
    predicted = p.drones_m + move[nearest]
    _, ahead = p.slot_tree.query(predicted, k)
    _, nearest = neighbours.tree(sub.slots_m[col_of_sub], g).query(p.slots_m[:g])
    _, behind = p.drone_tree.query(p.slots_m[:g] - move[nearest], min(k, n))
    return np.concatenate([np.repeat(np.arange(n), k), behind.ravel()]), np.concatenate(
        [ahead.ravel(), np.repeat(np.arange(g), behind.shape[1])]
    )


def _least(points: np.ndarray, potential: np.ndarray, queries: np.ndarray, k: int):
    """For each query q, the k smallest ``|p_i - q|^2 - potential_i`` and their i (exact).

    A nearest-neighbour search once each point is lifted by ``sqrt(top - potential_i)``. The
    potentials of an optimal assignment grow like a quadratic in the position (a shift and
    stretch of the formation), which would make the lift huge and the search slow; that
    quadratic ``p'Qp + 2p't`` is fitted, taken out exactly by a linear change of coordinates
    (``|S p - S^-1 (q + t)|^2`` with ``S^2 = I - Q``), and only the small remainder is lifted.
    """
    basis = np.column_stack(
        [points**2, 2 * points[:, [0, 0, 1]] * points[:, [1, 2, 2]], 2 * points, np.ones(len(points))]
    )
    coef = np.linalg.lstsq(basis, potential, rcond=None)[0]
    quad = np.array([[coef[0], coef[3], coef[4]], [coef[3], coef[1], coef[5]], [coef[4], coef[5], coef[2]]])
    lam, vec = np.linalg.eigh(np.eye(3) - quad)
    lam = np.clip(lam, 0.05, 20.0)
    quad = np.eye(3) - (vec * lam) @ vec.T
    shift = coef[6:9]
    rest = potential - np.einsum("ij,jk,ik->i", points, quad, points) - 2 * points @ shift
    top = rest.max()
    stretch, shrink = (vec * np.sqrt(lam)) @ vec.T, (vec / np.sqrt(lam)) @ vec.T
    tree = neighbours.tree(np.column_stack([points @ stretch, np.sqrt(np.maximum(top - rest, 0.0))]), len(queries))
    moved = (queries + shift) @ shrink
    d, idx = tree.query(np.column_stack([moved, np.zeros(len(queries))]), k)
    d, idx = d.reshape(len(queries), -1), idx.reshape(len(queries), -1)
    offset = (queries**2).sum(1) - (moved**2).sum(1) - top
    return d**2 + offset[:, None], idx


def _price(p: _Problem, u: np.ndarray, v: np.ndarray, k: int):
    """For every geometric column its k rows of least reduced cost, and for every row its k columns.

    Returns the worst reduced cost over all pairs and those pairs: the candidates of the next
    round if the worst is negative.
    """
    g = p.geometric
    shift = p.bonus_m2[:g] - v[:g]  # reduced cost = |a - b|^2 - u + shift
    col_reduced, near = _least(p.drones_m, u, p.slots_m[:g], min(k, len(u)))
    col_reduced += shift[:, None]
    row_reduced, near_col = _least(p.slots_m[:g], -shift, p.drones_m, min(k, g))
    row_reduced -= u[:, None]
    worst = float(min(col_reduced[:, 0].min(), row_reduced[:, 0].min()))
    rows = np.concatenate([near.ravel(), np.repeat(np.arange(len(u)), near_col.shape[1])])
    cols = np.concatenate([np.repeat(np.arange(g), near.shape[1]), near_col.ravel()])
    return worst, rows, cols


class _Swaps:
    """Cheap pricing between full rounds: the pairs a swap with a neighbour would make.

    A drone's neighbours may take its slot, and it may take its slot's neighbouring slots; these
    pairs hold most violations while the duals are far off, at a fraction of a full pricing.
    """

    def __init__(self, p: _Problem, k: int = 2 * NEIGHBOURS):
        g = p.geometric
        self.p = p
        self.drone_near = p.drone_tree.query(p.drones_m, min(k, len(p.drones_m)))[1]
        self.slot_near = p.slot_tree.query(p.slots_m[:g], min(k, g))[1]

    def violations(self, col_of_row: np.ndarray, u: np.ndarray, v: np.ndarray):
        g = self.p.geometric
        mine = np.flatnonzero(col_of_row < g)
        taken = col_of_row[mine]
        rows = np.concatenate([self.drone_near[mine].ravel(), np.repeat(mine, self.slot_near.shape[1])])
        cols = np.concatenate([np.repeat(taken, self.drone_near.shape[1]), self.slot_near[taken].ravel()])
        reduced = self.p.cost(rows, cols) - u[rows] - v[cols]
        bad = reduced < -TOLERANCE_M2
        return float(reduced.min(initial=0.0)), rows[bad], cols[bad]


def _solve(p: _Problem, warm: WarmStart | None = None):
    """(column of each row, certificate, row duals, column duals)."""
    n, ncols = p.shape
    pairs = n * p.geometric + (n if p.own_only else 0)
    if warm is not None and (
        len(warm.col_of_row) != n
        or len(warm.slot_dual_m2) != ncols
        or not ((warm.col_of_row >= 0) & (warm.col_of_row < ncols)).all()
    ):
        warm = None  # not for this problem
    v, col_of_row = (None, None) if warm is None else (warm.slot_dual_m2, warm.col_of_row)
    if n * p.geometric <= DENSE_PAIRS:
        cost = _dense_matrix(p)
        col_of_row, u, v, _ = solve_dense(cost, v, 0.0, col_of_row)
        return col_of_row, OptimalityCertificate(pairs, pairs, 1, worst_reduced_cost(cost, u, v)), u, v
    if warm is None:
        rows, cols = _sparse_edges(p)
        worst = -np.inf
    else:  # the warm matching and the nearest neighbours; pricing adds what is missing
        near_r, near_c = _sparse_edges(p, guided=False)
        rows, cols = _unique(np.concatenate([near_r, np.arange(n)]), np.concatenate([near_c, col_of_row]), ncols)
        worst = 0.0
    local = None if warm is not None else _Swaps(p)  # a warm start is expected to be right: price at once
    for rounds in range(1, MAX_ROUNDS + 1):
        col_of_row, u, v, _ = solve_sparse(rows, cols, p.cost(rows, cols), (n, ncols), v, -worst, col_of_row)
        slack, near_r, near_c = local.violations(col_of_row, u, v) if local else (0.0, (), ())
        if len(near_r) <= n // 20:  # little left to gain nearby: price every pair
            slack, near_r, near_c = _price(p, u, v, NEIGHBOURS)
            if slack >= -TOLERANCE_M2:
                return col_of_row, OptimalityCertificate(pairs, len(rows), rounds, slack), u, v
        worst = slack
        rows, cols = _unique(np.concatenate([rows, near_r]), np.concatenate([cols, near_c]), ncols)
    raise ArithmeticError(f"assignment did not converge in {MAX_ROUNDS} rounds (worst reduced cost {worst:.3g} m^2)")


def assign(
    drones_m: np.ndarray, goals_m: np.ndarray, reserve_m: np.ndarray | None = None, warm: WarmStart | None = None
) -> Assignment:
    """Every goal gets exactly one drone; with more drones than goals the spares go to reserve slots.

    Goals and reserve slots are matched in one problem, which keeps the CAPT property for the idle
    drones too: they are part of the optimal squared-distance matching instead of obstacles.
    Without reserve slots, spare drones stay where they are. ``warm`` may speed the solve up.
    """
    drones_m, goals_m = np.asarray(drones_m, float), np.asarray(goals_m, float)
    n, m = len(drones_m), len(goals_m)
    if n < m:
        raise InputError(f"{m} goal points need {m} drones but the fleet has {n}; add drones or use fewer goal points")
    if not (
        np.isfinite(drones_m).all()
        and np.isfinite(goals_m).all()
        and (reserve_m is None or np.isfinite(reserve_m).all())
    ):
        raise InputError(
            "drone, goal and reserve positions must all be finite numbers (a NaN or inf position was given)"
        )
    if reserve_m is not None and len(reserve_m) < n - m:
        raise InputError(f"{n - m} spare drones need as many reserve slots, only {len(reserve_m)} given")
    p = _problem(drones_m, goals_m, None if reserve_m is None else np.asarray(reserve_m, float))
    col_of_row, certificate, u, v = _solve(p, warm)
    goal_of = np.where(col_of_row < m, col_of_row, -1).astype(np.intp)
    reserve_of = np.where(col_of_row >= m, col_of_row - m, -1).astype(np.intp)
    cost = float(((drones_m - p.slots_m[col_of_row]) ** 2).sum())
    return Assignment(goal_of, reserve_of, cost, certificate, u, v)
