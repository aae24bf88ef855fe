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
) -> Descent:
    """Bring drones at ``start_m`` (M, 3) down to M of the free ``slots_m`` (ground) by way of
    the staging layer ``lift_m`` above them. ``columns_m`` (K, 3) are where drones out of
    control were last seen (a lost link): the column from each down to the ground is kept clear
    by the separation. ``points_m`` are drones hovering where they are (PX4's Hold, heard from),
    which come straight down once the others are down: the way keeps ``points_apart_m`` (default
    the separation) from them, not from their columns. Slots under either are not used. Raises SeparationError if no
    certified way is found (the caller then holds the drones where they are)."""
    sep = limits.min_separation_m
    columns = np.empty((0, 3)) if columns_m is None else np.asarray(columns_m, float).reshape(-1, 3)
    points = np.empty((0, 3)) if points_m is None else np.asarray(points_m, float).reshape(-1, 3)
    if len(columns) or len(points):  # the ground grid and a ring of spots around it, less those under them
        slots_m = np.vstack([slots_m, _ring(slots_m)])
    free = np.ones(len(slots_m), dtype=bool)
    for c in (*columns, *points):
        free &= np.linalg.norm(slots_m[:, :2] - c[:2], axis=1) >= sep
    if free.sum() < len(start_m):
        raise SeparationError(f"{len(start_m)} drones to bring down but only {free.sum()} ground spots are clear")
    slots = slots_m[free]
    lift = np.array([0.0, 0.0, lift_m])
    staging = slots + lift
    if len(slots) > len(start_m):  # which slots: those of the optimal matching onto all of them
        chosen = np.sort(assign(start_m, staging[:0], staging).reserve_of_drone)
    else:
        chosen = np.arange(len(slots))
    # Drones above the staging layer may stand in a tight formation: those the repair may expand.
    members = start_m[:, 2] > lift_m + sep
    move = plan_transition("abort to staging", start_m, members, staging[chosen], None, limits, limits.downwash_ratio)
    landing = line("abort landing", move.end_m, move.end_m - lift, limits)
    stages = (*move.stages, landing)
    trajectory = Trajectory(stages)
    if len(columns):
        clearance = column_clearance(trajectory, columns, limits)
        if clearance < sep:
            raise SeparationError(
                f"the way down passes {clearance:.2f} m from a lost drone's column (separation {sep:g} m)"
            )
    if len(points):
        clearance, apart = column_clearance(trajectory, points, limits, down=False), points_apart_m or sep
        if clearance < apart:
            raise SeparationError(f"the way down passes {clearance:.2f} m from a held drone (to keep {apart:.2f} m)")
    slot_of_row = np.flatnonzero(free)[chosen[move.assignment.goal_of_drone]]  # (beyond the slots: the ring)
    return Descent(trajectory, slot_of_row, certify_stages(stages, sep, limits.downwash_ratio))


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
    speed = limits.top_speed_mps
    worst = np.inf
    for t in np.arange(from_s, trajectory.duration_s + COLUMN_DT_S, COLUMN_DT_S):
        p = trajectory.evaluate(min(t, trajectory.duration_s))
        worst = min(worst, column_distance(p if rows is None else p[rows], columns_m, down))
    return worst - speed * COLUMN_DT_S / 2


def column_distance(points_m: np.ndarray, columns_m: np.ndarray, down: bool = True) -> float:
    """Least distance from ``points_m`` (P, 3) to the vertical segments from ``columns_m`` down to
    the ground (without ``down``: to the points ``columns_m`` themselves)."""
    horizontal = np.linalg.norm(points_m[:, None, :2] - columns_m[None, :, :2], axis=2)
    above = points_m[:, None, 2] - columns_m[None, :, 2]
    above = np.maximum(above, 0.0) if down else np.abs(above)  # a column: beyond its top, not its side
    return float(np.hypot(horizontal, above).min(initial=np.inf))
