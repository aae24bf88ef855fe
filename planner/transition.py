"""Transitions between formations: optimal assignment, straight lines, one shared s(t), and the
automatic repair when the certificate finds drones too close.

Direct move first: CAPT says drones stay at least D/sqrt(2) apart when start and goal sets are at
least D apart, so formations spaced under sqrt(2) x separation can come too close in transit.
Then the repair, *expand, move, contract*: the tight formation is first scaled up about the
middle of its base (a homothety, along which every pairwise distance only grows and no drone
descends), the move happens between sets spaced at least sqrt(2) x separation, and the target
is then scaled back down (distances only shrink to the formation's own spacing). Each phase is
re-certified; if it still fails, the expansion grows, and at last the planner refuses, naming
the transition and the pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.assignment import Assignment, WarmStart, assign
from planner.errors import SeparationError
from planner.limits import Limits
from planner.profiling import Stopwatch, timer
from planner.sampling import min_spacing
from planner.separation import SeparationReport, certify_stages
from planner.timing import line_profile
from planner.trajectory import LineStage

#: Spacing the repair expands tight formations to, as a multiple of the separation: sqrt(2) and a margin.
EXPANDED_SPACING = np.sqrt(2.0) * 1.05
GROWTH_TRIES = (1.0, 1.25, 1.6)


@dataclass(frozen=True)
class TransitionPlan:
    stages: tuple[LineStage, ...]
    assignment: Assignment
    end_m: np.ndarray  # (N, 3)
    repaired: bool
    report: SeparationReport


def line(name: str, start_m: np.ndarray, end_m: np.ndarray, limits: Limits) -> LineStage:
    delta = end_m - start_m
    return LineStage(name, start_m, delta, line_profile(delta, limits))


def expand(points_m: np.ndarray, members: np.ndarray, spacing_m: float) -> np.ndarray:
    """Scale the member points about the middle of their base until they are ``spacing_m`` apart."""
    if not members.any():
        return points_m
    group = points_m[members]
    current = min_spacing(group)
    if current >= spacing_m:
        return points_m
    centre = np.array([group[:, 0].mean(), group[:, 1].mean(), group[:, 2].min()])
    out = points_m.copy()
    out[members] = centre + (group - centre) * (spacing_m / current)
    return out


def plan_transition(
    name: str,
    start_m: np.ndarray,
    start_members: np.ndarray,
    goals_m: np.ndarray,
    reserve_m: np.ndarray | None,
    limits: Limits,
    downwash_ratio: float = 1.0,
    stopwatch: Stopwatch | None = None,
    warm: WarmStart | None = None,
) -> TransitionPlan:
    """Move N drones from ``start_m`` onto ``goals_m`` (spares to ``reserve_m``), certified.

    ``start_members`` marks the drones that start in a formation (those the repair may expand);
    ``warm`` starts the assignment from a related one.
    """
    clock = timer(stopwatch)
    sep = limits.min_separation_m
    with clock("assignment"):
        a = assign(start_m, goals_m, reserve_m, warm)
    with clock("trajectories"):
        end = a.targets(goals_m, reserve_m if reserve_m is not None else start_m)
        direct = (line(name, start_m, end, limits),)
    with clock("certificate"):  # complete if it passes; if not, one violation is enough to repair
        report = certify_stages(direct, sep, downwash_ratio, first_violation=True)
    if report.ok:
        return TransitionPlan(direct, a, end, False, report)

    # Every drone flies and the start set is scaled whole or not at all: both sets then change by
    # homotheties, which leave the optimal squared-distance matching unchanged. Otherwise re-solve.
    same_matching = len(start_m) == len(goals_m) and (start_members.all() or not start_members.any())
    goal_members = np.ones(len(goals_m), dtype=bool)
    for growth in GROWTH_TRIES:
        wide = sep * EXPANDED_SPACING * growth
        start_wide = expand(start_m, start_members, wide)
        goals_wide = expand(goals_m, goal_members, wide)
        if not same_matching:
            with clock("assignment"):
                a = assign(start_wide, goals_wide, reserve_m)
        with clock("trajectories"):
            end_wide = a.targets(goals_wide, reserve_m if reserve_m is not None else start_wide)
            end = a.targets(goals_m, reserve_m if reserve_m is not None else start_wide)
            stages = tuple(
                line(f"{name} ({part})", p, q, limits)
                for part, p, q in (
                    ("expand", start_m, start_wide),
                    ("move", start_wide, end_wide),
                    ("contract", end_wide, end),
                )
                if not np.array_equal(p, q)
            )
        with clock("certificate"):
            report = certify_stages(stages, sep, downwash_ratio)
        if report.ok:
            return TransitionPlan(stages, a, end, True, report)
    worst = ", ".join(f"drones {v['i']} and {v['j']} at {v['distance_m']:.2f} m" for v in report.violations[:3])
    raise SeparationError(
        f"{name}: cannot keep {sep:g} m separation even after expanding the formations ({len(report.violations)} close pairs: {worst}); "
        "space the formations wider (larger size_m or fewer drones) or move reserve slots away"
    )
