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
from planner.limits import Limits
from planner.separation import SeparationReport, certify_stages
from planner.trajectory import Trajectory
from planner.transition import line, plan_transition


@dataclass(frozen=True)
class Descent:
    trajectory: Trajectory  # one row per drone brought down, in the order of ``start_m``
    slot_of_row: np.ndarray  # the ground slot each row lands on
    report: SeparationReport

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


def plan_descent(start_m: np.ndarray, slots_m: np.ndarray, lift_m: float, limits: Limits) -> Descent:
    """Bring drones at ``start_m`` (M, 3) down to M of the free ``slots_m`` (K >= M, ground) by
    way of the staging layer ``lift_m`` above them. Raises SeparationError if no certified way
    is found (the caller then holds the drones where they are)."""
    lift = np.array([0.0, 0.0, lift_m])
    staging = slots_m + lift
    if len(slots_m) > len(start_m):  # which slots: those of the optimal matching onto all of them
        chosen = np.sort(assign(start_m, staging[:0], staging).reserve_of_drone)
    else:
        chosen = np.arange(len(slots_m))
    sep = limits.min_separation_m
    # Drones above the staging layer may stand in a tight formation: those the repair may expand.
    members = start_m[:, 2] > lift_m + sep
    move = plan_transition("abort to staging", start_m, members, staging[chosen], None, limits, limits.downwash_ratio)
    landing = line("abort landing", move.end_m, move.end_m - lift, limits)
    stages = (*move.stages, landing)
    slot_of_row = chosen[move.assignment.goal_of_drone]
    return Descent(Trajectory(stages), slot_of_row, certify_stages(stages, sep, limits.downwash_ratio))
