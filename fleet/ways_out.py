"""Ways off the plan that stay certified: pause, resume, and the way down after an abort.

Each takes the leg being flown and returns the leg to fly instead, with a sentence for the flight
record. They are computed once, where the whole fleet is known (``Fleet``, or the coordinator of a
``ShardedFleet``, which sends the new leg to its workers), so every drone flies the same one.
"""

from __future__ import annotations

import numpy as np

from fleet.clock import Leg
from planner.descent import plan_descent
from planner.show import Show
from planner.warp import plan_pause, plan_resume


def _bounds(maxima: dict[str, float]) -> str:
    return f"accel <= {maxima['a_mps2']:.2f} m/s^2, jerk <= {maxima['j_mps3']:.2f} m/s^3"


def paused(leg: Leg, show: Show, t_s: float) -> tuple[Leg, str] | None:
    """The show clock slowed to a stop from clock time ``t_s``: every drone stops on its certified
    path. None if the leg is already paused (or has not begun: a way down about to start)."""
    if leg.warp.paused or t_s < leg.start_s:
        return None
    ramp, maxima = plan_pause(leg.trajectory, show.limits, leg.warp, t_s - leg.start_s)
    return leg.warped(leg.warp.then(ramp)), (
        f"pause: stopped on the plan at t={leg.start_s + ramp.t1_s:.1f} s "
        f"(ramp {ramp.duration_s:g} s from t={leg.start_s + ramp.t0_s:.1f} s; {_bounds(maxima)})"
    )


def resumed(leg: Leg, show: Show, t_s: float) -> tuple[Leg, str] | None:
    """The show clock back to full speed from a pause. None if not paused, or on a way down."""
    if not leg.warp.paused or leg.kind != "show":
        return None
    ramp, maxima = plan_resume(leg.trajectory, show.limits, leg.warp, t_s - leg.start_s)
    return leg.warped(leg.warp.then(ramp)), (
        f"resume: full speed again at t={leg.start_s + ramp.t1_s:.1f} s (ramp {ramp.duration_s:g} s; {_bounds(maxima)})"
    )


def stop_time(paused_leg: Leg) -> float:
    """The clock time a paused leg comes to rest."""
    return paused_leg.start_s + paused_leg.warp.ramps[-1].t1_s


def way_down(
    paused_leg: Leg,
    show: Show,
    slots: list[int],
    t_s: float,
    lost_m: np.ndarray | None = None,
    exiting_m: dict[int, np.ndarray] | None = None,
    held_m: np.ndarray | None = None,
    why: str = "abort",
    held_apart_m: float | None = None,
    lost_reach_m: np.ndarray | None = None,
) -> tuple[Leg, str]:
    """The certified way down for the drones flying ``slots``, from where the paused leg stops
    them to the show's ground slots, starting once they stand still (and not before ``t_s``),
    clear of the columns below ``lost_m`` (where drones whose link is lost were last seen) and of
    ``held_m`` (drones hovering in PX4's Hold, heard from; they land once the others are down). Slots
    in ``exiting_m`` start where they stopped on their own way out instead. The lights keep the
    colours they stopped with; ``why`` heads the sentence; ``held_apart_m`` is kept from
    the held ones (default the separation); ``lost_reach_m`` how far from where it was last seen
    each lost one may hover. Raises SeparationError when none is found."""
    stop_t = stop_time(paused_leg)
    start_m = paused_leg.positions(stop_t, slots)
    for row, slot in enumerate(slots):
        if exiting_m and slot in exiting_m:
            start_m[row] = exiting_m[slot]
    descent = plan_descent(
        start_m, show.slots_m, show.staging_lift_m, show.limits, lost_m, held_m, held_apart_m, lost_reach_m
    )
    begin = max(stop_t, t_s)
    colors = paused_leg.colors_at(stop_t, show.lights)
    leg = Leg(descent.trajectory, begin, slot_rows=np.array(slots), colors=colors, kind="abort", previous=paused_leg)
    clear_of = []
    if lost_m is not None and len(lost_m):
        clear_of.append(f"the columns below {len(lost_m)} lost or descending drones")
    if held_m is not None and len(held_m):
        clear_of.append(f"{len(held_m)} hovering ones")
    return leg, (
        f"{why}: way down for {len(slots)} drones certified {descent.report.min_distance_m:.2f} m apart"
        f"{' and clear of ' + ' and '.join(clear_of) if clear_of else ''}; "
        f"descending from t={begin:.1f} s for {descent.duration_s:.1f} s"
    )
