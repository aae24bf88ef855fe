"""The way down from anywhere: an abort planned like the show's own end, and certified like it.

From where the drones stand (paused on their paths, so at rest), each is assigned to a ground
slot's staging point by the same optimal assignment as every transition, flies there in a
straight line on one shared s(t) (expanded first if the start is tight, as the transition planner
repairs any move), and all descend vertically together, keeping the grid's spacing. The whole
way is certified in continuous time against the separation. Landing in place instead stacks
drones that share a column in a vertical formation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from planner.assignment import assign
from planner.errors import SeparationError
from planner.limits import Limits
from planner.sampling import min_spacing
from planner.separation import SeparationReport, certify_stages
from planner.trajectory import Trajectory
from planner.transition import line, plan_transition


@dataclass(frozen=True)
class Descent:
    trajectory: Trajectory  # one row per drone brought down, in the order of ``start_m``
    slot_of_row: np.ndarray  # the ground slot each row lands on (past the show's slots: a spot around them)
    report: SeparationReport

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


def plan_descent(
    start_m: np.ndarray,
    slots_m: np.ndarray,
    lift_m: float,
    limits: Limits,
    columns_m: np.ndarray | None = None,
    points_m: np.ndarray | None = None,
    points_apart_m: float | None = None,
    columns_reach_m: np.ndarray | None = None,
) -> Descent:
    """Bring drones at ``start_m`` (M, 3) down to M of the free ``slots_m`` (ground) by way of
    the staging layer ``lift_m`` above them. ``columns_m`` (K, 3) are where drones out of
    control were last seen (a lost link): the column from each down to the ground is kept clear
    by the separation, beyond ``columns_reach_m`` (K,), how far from there each may have flown
    on. ``points_m`` are drones hovering where they are (PX4's Hold, heard from), which come
    straight down once the others are down: the way keeps ``points_apart_m`` (default the
    separation) from them, not from their columns. Slots under either are not used. A drone
    that starts nearer than it should (its plan put it there) is never brought nearer. When the
    optimal matching's straight ways pass too near, the spots are matched again with those ways
    ruled out, stepping aside first (``_clear_matching``). Raises SeparationError if no
    certified way is found (the caller then holds the drones where they are)."""
    sep = limits.min_separation_m
    columns = np.empty((0, 3)) if columns_m is None else np.asarray(columns_m, float).reshape(-1, 3)
    points = np.empty((0, 3)) if points_m is None else np.asarray(points_m, float).reshape(-1, 3)
    reach = np.zeros(len(columns)) if columns_reach_m is None else np.asarray(columns_reach_m, float)
    if len(columns) or len(points):  # the ground grid and a ring of spots around it, less those under them
        slots_m = np.vstack([slots_m, _ring(slots_m)])
    free = np.ones(len(slots_m), dtype=bool)
    for c, r in zip([*columns, *points], [*reach, *np.zeros(len(points))]):
        free &= np.linalg.norm(slots_m[:, :2] - c[:2], axis=1) >= sep + r
    if free.sum() < len(start_m):
        raise SeparationError(f"{len(start_m)} drones to bring down but only {free.sum()} ground spots are clear")
    slots = slots_m[free]
    staging = slots + [0.0, 0.0, lift_m]
    # Each drone keeps what it must from the drones out of control, or where it starts if nearer.
    margin = _sampling_margin_m(limits)
    keep = [
        _Keep(obstacles, down, full, np.minimum(full, row_distances(start_m, obstacles, down, beyond) - margin), beyond)
        for obstacles, down, full, beyond in (
            (columns, True, sep, reach),
            (points, False, points_apart_m or sep, np.zeros(len(points))),
        )
        if len(obstacles)
    ]
    if len(slots) > len(start_m):  # which slots: those of the optimal matching onto all of them
        chosen = np.sort(assign(start_m, staging[:0], staging).reserve_of_drone)
    else:
        chosen = np.arange(len(slots))
    # Drones above the staging layer may stand in a tight formation: those the repair may expand.
    members = start_m[:, 2] > lift_m + sep
    move = plan_transition("abort to staging", start_m, members, staging[chosen], None, limits, limits.downwash_ratio)
    stages = (*move.stages, line("abort landing", move.end_m, move.end_m - [0.0, 0.0, lift_m], limits))
    goal_of_drone = chosen[move.assignment.goal_of_drone]
    trajectory = Trajectory(stages)
    short = _too_near(trajectory, keep, limits)
    for step_out in (False, True) if len(start_m) * len(staging) <= REMATCH_MAX_PAIRS else ():
        if not short:
            break
        detour = _clear_matching(start_m, staging, lift_m, keep, limits, step_out)
        if detour is not None:
            stages, goal_of_drone = detour
            trajectory = Trajectory(stages)
            short = _too_near(trajectory, keep, limits)
    if short:
        raise SeparationError(short)
    slot_of_row = np.flatnonzero(free)[goal_of_drone]  # (beyond the slots: the ring)
    return Descent(trajectory, slot_of_row, certify_stages(stages, sep, limits.downwash_ratio))


@dataclass(frozen=True)
class _Keep:
    """What the way down keeps from drones out of control: their columns down to the ground
    (``down``) or the points where they hover, ``full_m`` beyond ``beyond_m`` (their reach), or
    ``need_m`` for each drone (less for one that starts nearer: no nearer than that)."""

    obstacles_m: np.ndarray
    down: bool
    full_m: float
    need_m: np.ndarray
    beyond_m: np.ndarray


def _too_near(trajectory: Trajectory, keep: list[_Keep], limits: Limits) -> str:
    """Where the way passes nearer than it must to a drone out of control, said; "" if nowhere."""
    for k in keep:
        clearance = column_clearances(trajectory, k.obstacles_m, limits, k.down, beyond_m=k.beyond_m)
        worst = int(np.argmin(clearance - k.need_m))
        if clearance[worst] < k.need_m[worst] - 1e-9:
            what = "a lost drone's column" if k.down else "a held drone"
            return f"the way down passes {clearance[worst]:.2f} m from {what} (to keep {k.need_m[worst]:.2f} m)"
    return ""


#: The cost of a way that passes too near, against squared metres: ruled out while others exist.
TOO_NEAR_COST = 1e9
#: Above this many drone-spot pairs the spots are not matched again (a dense matching of 2,000
#: drones takes about a second; the show holds while a way down is planned).
REMATCH_MAX_PAIRS = 4_000_000
#: How many times the drones whose stepping-aside ways come too near each other are matched again.
REMATCH_TRIES = 8


def _clear_matching(
    start_m: np.ndarray, staging_m: np.ndarray, lift_m: float, keep: list[_Keep], limits: Limits, step_out: bool
):
    """A way down that steps aside first: each drone flies level to above a ground spot, then
    straight down to it, the spots matched with the ways that pass too near the drones out of
    control ruled out (minimum squared distance otherwise). A straight way from above a drone
    out of control nears it at once; stepping aside level only moves away. With ``step_out``, a
    drone that stands nearer to one than it should (in its column, say) first steps out level,
    away from it, to the full distance (``_stepped_out``): every spot may lie past the column.
    Ruling ways out leaves a matching that is no longer the optimal one, whose straight ways may
    cross: the drones of each pair that come too near are then matched again, their spots made
    as costly as the farthest (REMATCH_TRIES times at most). Its stages, and the staging spot
    of each drone; None if they are not certified apart."""
    out_m = _stepped_out(start_m, keep, limits) if step_out else start_m
    too_near = np.zeros((len(start_m), len(staging_m)), dtype=bool)
    for k in keep:
        for c, r in zip(k.obstacles_m, k.beyond_m):
            near = _stepping_aside_distance(out_m, staging_m, c, k.down) - r
            too_near |= near < k.need_m[:, None] + _sampling_margin_m(limits) - 1e-9
    cost = ((out_m[:, None, :2] - staging_m[None, :, :2]) ** 2).sum(axis=2)
    crossing = np.zeros_like(cost)
    first = (line("abort: step out", start_m, out_m, limits),) if (out_m != start_m).any() else ()
    for _ in range(REMATCH_TRIES):
        _, goal_of_drone = linear_sum_assignment(cost + crossing + TOO_NEAR_COST * too_near)  # (each gets a spot)
        end = staging_m[goal_of_drone]
        level = np.column_stack([end[:, :2], start_m[:, 2]])
        stages = (
            *first,
            line("abort: step aside", out_m, level, limits),
            line("abort to staging", level, end, limits),
            line("abort landing", end, end - [0.0, 0.0, lift_m], limits),
        )
        report = certify_stages(stages, limits.min_separation_m, limits.downwash_ratio)
        if report.ok:
            return stages, goal_of_drone
        rows = np.unique(np.concatenate([report.violations["i"], report.violations["j"]]))
        crossing[rows, goal_of_drone[rows]] += cost.max()
    return None


#: Horizontal headings tried for a drone stepping out of a column, and the step along them (m).
STEP_OUT_HEADINGS = 16
STEP_OUT_STEP_M = 0.05


def _stepped_out(start_m: np.ndarray, keep: list[_Keep], limits: Limits) -> np.ndarray:
    """Where each drone stands after stepping out level from every drone out of control it
    stands nearer to than it should (beyond that one's reach): along the heading, of those that
    move away from all of them, that leaves it farthest from the other drones, just far enough.
    (Distance from a point along a line is convex: a heading that starts away stays away.) A
    drone that cannot step out, or needs not, stays."""
    out = start_m.copy()
    margin = _sampling_margin_m(limits)
    headings = np.linspace(0.0, 2 * np.pi, STEP_OUT_HEADINGS, endpoint=False)
    unit = np.column_stack([np.cos(headings), np.sin(headings), np.zeros(STEP_OUT_HEADINGS)])
    obstacles = [(c, k.down, k.full_m + r) for k in keep for c, r in zip(k.obstacles_m, k.beyond_m)]
    for i in range(len(start_m)):
        near = [
            (c, down, d) for c, down, d in obstacles if row_distances(start_m[i : i + 1], c[None], down)[0] < d + margin
        ]
        if not near:
            continue
        ok = np.ones(STEP_OUT_HEADINGS, dtype=bool)
        for c, _, _ in near:
            ok &= unit[:, :2] @ (start_m[i, :2] - c[:2]) >= 0.0
        steps = np.arange(STEP_OUT_STEP_M, 2 * max(d for _, _, d in near) + margin, STEP_OUT_STEP_M)
        others = np.delete(out, i, axis=0)
        best, best_gap = None, -np.inf
        for u in unit[ok]:
            points = start_m[i] + steps[:, None] * u
            clear = np.ones(len(steps), dtype=bool)
            for c, down, d in near:
                clear &= row_distances(points, c[None], down) >= d + margin
            if not clear.any():
                continue
            end = points[np.argmax(clear)]
            gap = np.linalg.norm(others - end, axis=1).min(initial=np.inf)
            if gap > best_gap:
                best, best_gap = end, gap
        if best is not None:
            out[i] = best
    return out


def _stepping_aside_distance(start_m: np.ndarray, staging_m: np.ndarray, c: np.ndarray, down: bool) -> np.ndarray:
    """(M, S): the least distance to ``c`` (a column down from it, with ``down``) of each drone's
    way level from its start to above each staging spot, then straight down to the ground."""
    a, b = start_m[:, None, :2], staging_m[None, :, :2]
    step = b - a
    along = np.clip(((c[:2] - a) * step).sum(axis=2) / np.maximum((step**2).sum(axis=2), 1e-12), 0.0, 1.0)
    level_h = np.linalg.norm(a + along[..., None] * step - c[:2], axis=2)
    rise = start_m[:, None, 2] - c[2]  # the level way's height over c
    level = np.hypot(level_h, np.maximum(rise, 0.0) if down else np.abs(rise))
    below_h = np.linalg.norm(b - c[:2], axis=2)
    if down:  # both reach the ground: their horizontal distance
        return np.minimum(level, below_h)
    top = np.maximum(start_m[:, None, 2], staging_m[None, :, 2])
    over = np.maximum(c[2] - top, 0.0)  # (the way down reaches the ground, under any point)
    return np.minimum(level, np.hypot(below_h, over))


def _ring(slots_m: np.ndarray) -> np.ndarray:
    """Ground spots one grid step outside the slots' bounding box, at the grid's spacing."""
    if len(slots_m) < 2:
        return np.empty((0, 3))
    step = min_spacing(slots_m[:, :2])
    (x0, y0), (x1, y1) = slots_m[:, :2].min(axis=0) - step, slots_m[:, :2].max(axis=0) + step
    xs, ys = np.arange(x0, x1 + step / 2, step), np.arange(y0, y1 + step / 2, step)
    edge = [(x, y) for x in xs for y in ys if x in (xs[0], xs[-1]) or y in (ys[0], ys[-1])]
    return np.column_stack([np.array(edge), np.full(len(edge), slots_m[:, 2].min())])


#: Sampling step of the clearance from lost drones' columns; the bound takes off what a drone can
#: move between samples.
COLUMN_DT_S = 0.05


def column_clearance(
    trajectory: Trajectory,
    columns_m: np.ndarray,
    limits: Limits,
    down: bool = True,
    from_s: float = 0.0,
    rows: np.ndarray | None = None,
) -> float:
    """Lower bound of the distance of every drone (or of ``rows``) to the vertical segments from
    ``columns_m`` down to the ground (without ``down``: to the points themselves), over the
    trajectory from ``from_s`` on (samples every COLUMN_DT_S, minus the most a drone at the
    show's speed limits moves in half a step)."""
    return float(column_clearances(trajectory, columns_m, limits, down, from_s, rows).min(initial=np.inf))


def column_clearances(
    trajectory: Trajectory,
    columns_m: np.ndarray,
    limits: Limits,
    down: bool = True,
    from_s: float = 0.0,
    rows: np.ndarray | None = None,
    beyond_m: np.ndarray | None = None,
) -> np.ndarray:
    """``column_clearance`` for each drone (or each of ``rows``), beyond ``beyond_m`` of each column."""
    worst = np.inf
    for t in np.arange(from_s, trajectory.duration_s + COLUMN_DT_S, COLUMN_DT_S):
        p = trajectory.evaluate(min(t, trajectory.duration_s))
        worst = np.minimum(worst, row_distances(p if rows is None else p[rows], columns_m, down, beyond_m))
    return worst - _sampling_margin_m(limits)


def _sampling_margin_m(limits: Limits) -> float:
    """The most a drone at the show's speed limit moves in half a COLUMN_DT_S step."""
    return limits.top_speed_mps * COLUMN_DT_S / 2


def row_distances(
    points_m: np.ndarray, columns_m: np.ndarray, down: bool = True, beyond_m: np.ndarray | None = None
) -> np.ndarray:
    """(P,): the least distance from each of ``points_m`` to the vertical segments from
    ``columns_m`` down to the ground (without ``down``: to the points ``columns_m`` themselves),
    less ``beyond_m`` of each."""
    horizontal = np.linalg.norm(points_m[:, None, :2] - columns_m[None, :, :2], axis=2)
    above = points_m[:, None, 2] - columns_m[None, :, 2]
    above = np.maximum(above, 0.0) if down else np.abs(above)  # a column: beyond its top, not its side
    distance = np.hypot(horizontal, above) - (0.0 if beyond_m is None else np.asarray(beyond_m)[None])
    return distance.min(axis=1, initial=np.inf)


def column_distance(points_m: np.ndarray, columns_m: np.ndarray, down: bool = True) -> float:
    """The least of ``row_distances``."""
    return float(row_distances(points_m, columns_m, down).min(initial=np.inf))
