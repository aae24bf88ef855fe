"""A drone leaving the show: out of the formation away from the audience, down a clear lane.

The drone keeps flying its own certified path until its next moment of rest on it (a hold, or the
staging layer), so it never brakes across a neighbour's way. From there it goes straight down if
nothing comes below it, or else flies straight back (+y, away from the audience) to a lane behind
every other drone's remaining plan and straight down there. The exit is checked against every other drone's remaining plan in
continuous time: at samples every ``dt``, with the most the pair can close between samples (both
speed bounds times half the step) taken off the distance.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.descent import column_distance
from planner.errors import SeparationError
from planner.limits import Limits
from planner.trajectory import HoldStage, PolyStage, Trajectory
from planner.transition import line

#: Show time searched ahead for the leaving drone's next rest, seconds.
REST_SEARCH_S = 60.0
CHECK_DT_S = 0.05
#: Samples taken at once (times x drones x 3 floats) where a whole show would not fit.
CHUNK = 256
#: Lanes tried, in separations behind the rearmost point of anyone's remaining plan.
LANES = (2.0, 3.0, 5.0)
#: Below this height (m) a drone at rest is on the ground: it has nowhere to leave from.
GROUND_M = 0.05


@dataclass(frozen=True)
class Exit:
    leave_tau_s: float  # show time the drone leaves its path (at rest there)
    trajectory: Trajectory  # one drone: back to the lane, then down
    min_distance_m: float  # certified lower bound against everyone else

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


def _next_rest(trajectory: Trajectory, drone: int, tau_s: float) -> float:
    """The first show time at or after ``tau_s`` when the drone stands still on its path: in a
    hold, or where one stage ends at rest and the next begins (a formation that moves is never
    at rest, so the next rest may be the staging layer after the return; a grid would miss
    that instant)."""
    end = min(tau_s + REST_SEARCH_S, trajectory.duration_s)
    grid = np.arange(tau_s, end + CHECK_DT_S, CHECK_DT_S)
    starts = trajectory.starts_s
    times = np.union1d(grid, starts[(starts >= tau_s) & (starts <= end)])
    for t in times:
        if (
            np.linalg.norm(trajectory.evaluate(t, 1)[drone]) < 1e-6
            and np.linalg.norm(trajectory.evaluate(t, 2)[drone]) < 1e-6
        ):
            return float(t)
    return float(trajectory.duration_s)


def _rearmost(trajectory: Trajectory, tau_s: float, others: np.ndarray) -> float:
    """The largest y any of ``others`` reaches from show time ``tau_s`` on: exact on line and hold
    stages (y moves monotonically between their ends), sampled finely on per-drone polynomials."""
    first = int(np.searchsorted(trajectory.starts_s, tau_s, side="right")) - 1
    rear = -np.inf
    for stage in trajectory.stages[max(first, 0) :]:
        if isinstance(stage, PolyStage):  # between samples 0.05 s apart, far less than a lane's margin
            times = np.arange(0.0, stage.duration_s + CHECK_DT_S, CHECK_DT_S)
            rear = max(rear, max(float(stage.evaluate(t)[others, 1].max()) for t in times))
        else:
            rear = max(rear, float(stage.start_m[others, 1].max()), float(stage.end_m[others, 1].max()))
    return rear


def plan_exit(
    trajectory: Trajectory,
    drone: int,
    tau_s: float,
    others: np.ndarray,
    limits: Limits,
    speed_bound_mps: float,
    ways: tuple = (),
    columns_m: np.ndarray | None = None,
) -> Exit:
    """The exit of ``drone`` asked at show time ``tau_s``, certified against the rows ``others``
    flying the rest of ``trajectory``, ``ways`` (``planner.insertion.Way``: spares waiting
    aloft behind the show, other ways off the plan) and the columns below ``columns_m`` (drones
    out of control); ``speed_bound_mps`` bounds their speed (the show's limits report). Raises
    SeparationError when no lane tried is clear."""
    sep = limits.min_separation_m
    leave = _next_rest(trajectory, drone, tau_s)
    start = trajectory.evaluate(leave)[drone]
    if start[2] < GROUND_M:
        raise SeparationError(f"drone {drone}: its path has no rest in the air from show time {tau_s:.1f} s")
    routes = [(start, start * [1, 1, 0])]  # straight down, where nothing comes below it
    for rear in _rears(trajectory, leave, others, ways):
        for lane in LANES:
            back = np.array([start[0], max(rear, start[1]) + lane * sep, start[2]])
            routes.append((back, back * [1, 1, 0]))
    best = -np.inf
    for via, ground in routes:
        legs = [(start, via), (via, ground)]
        stages = tuple(
            line(f"leave {k}", a[None], b[None], limits) for k, (a, b) in enumerate(legs) if not np.allclose(a, b)
        )
        exit_traj = Trajectory(stages)
        bound = _certify(trajectory, exit_traj, leave, others, speed_bound_mps, limits, ways, columns_m)
        if bound >= sep:
            return Exit(leave, exit_traj, bound)
        best = max(best, bound)
    raise SeparationError(
        f"drone {drone}: no clear way out of the show (closest {best:.2f} m to another drone's plan, separation {sep:g} m)"
    )


def _certify(
    show: Trajectory,
    exit_traj: Trajectory,
    leave: float,
    others: np.ndarray,
    others_speed: float,
    limits: Limits,
    ways: tuple = (),
    columns_m: np.ndarray | None = None,
) -> float:
    """Lower bound of the distance between the exit and every other drone over the exit (less
    each way's own margin), and the columns below ``columns_m``."""
    dt = CHECK_DT_S
    times = np.arange(0.0, exit_traj.duration_s + dt, dt)
    slack = (limits.top_speed_mps + others_speed) * dt / 2
    me = exit_traj.sample(times)[:, 0]
    worst = float(_closest_to_plan(show, me, np.minimum(leave + times, show.duration_s), others).min(initial=np.inf))
    if columns_m is not None and len(columns_m):
        worst = min(worst, column_distance(me, np.asarray(columns_m, float).reshape(-1, 3)))
    return min(worst, _closest_to_ways(ways, leave + times, me)) - slack


@dataclass(frozen=True)
class HeldDescent:
    """When a drone held off its plan comes straight down: after hovering where it is for
    ``wait_s`` of show time, or (None) not before the show's air part ends, hovering till then;
    ``clearance_m`` bounds everyone's distance to it meanwhile."""

    wait_s: float | None
    clearance_m: float


def plan_held_descent(
    trajectory: Trajectory,
    top_m: np.ndarray,
    tau_s: float,
    until_tau_s: float,
    others: np.ndarray,
    speed_bound_mps: float,
    separation_m: float,
    land_mps: float,
    lag_s: float,
    wait_step_s: float = 0.5,
    dt_s: float = CHECK_DT_S,
) -> HeldDescent:
    """The first wait (in steps of ``wait_step_s``) after which a drone hovering at ``top_m`` from
    show time ``tau_s`` can come straight down, keeping ``separation_m`` from the rows ``others``
    flying ``trajectory`` up to ``until_tau_s`` (the show's way down after that is planned clear
    of it): clear of where it hovers while it waits, then of the column from the ground up to the
    highest it can still be (it stays at ``top_m`` for ``lag_s``, to stop and turn to landing, then
    descends at ``land_mps`` at least). A pause only leaves it lower than that, so the bound holds
    through one. Hovering, it keeps ``separation_m`` from each other drone's plan, or, from one
    the plan has nearer now, no nearer than that (to within two sampling steps' slack): where
    it hovers it was when taken out (a drone whose position is in doubt needs more than the
    formation's spacing). Raises SeparationError if it cannot even hover where it is until it
    could descend, or to ``until_tau_s``."""
    offsets = np.arange(0.0, max(until_tau_s - tau_s, 0.0) + dt_s, dt_s)
    times = np.minimum(tau_s + offsets, trajectory.duration_s)
    slack = speed_bound_mps * dt_s / 2
    need = _no_nearer_than_now(trajectory, tau_s, others, top_m, separation_m, slack)
    hover, closest, short = _hover_samples(trajectory, top_m, times, others, slack, need)
    near = closest < separation_m + slack
    far = float(closest[~near].min(initial=np.inf)) - slack  # the column's distance to all the others
    hovering, shortest = np.minimum.accumulate(hover), np.minimum.accumulate(short)  # from tau_s up to each sample
    near_them = trajectory.sample(times)[:, others[near]] if near.any() else np.zeros((len(times), 0, 3))
    horizontal, height = np.linalg.norm(near_them[..., :2] - top_m[:2], axis=2), near_them[..., 2]
    best = -np.inf
    for start in range(0, len(offsets), max(1, round(wait_step_s / dt_s))):
        if start and shortest[start - 1] < 0.0:
            raise SeparationError(
                f"held {hovering[start - 1]:.2f} m from another drone's plan before its column is clear "
                f"(best way down {best:.2f} m; separation {separation_m:g} m, or no nearer than it is)"
            )
        rest = offsets[start:] - offsets[start]
        highest = np.maximum(top_m[2] - land_mps * np.maximum(rest - lag_s, 0.0), 0.0)
        above = np.maximum(height[start:] - highest[:, None], 0.0)
        clear = min(float(np.hypot(horizontal[start:], above).min(initial=np.inf)) - slack, far)
        if clear >= separation_m:
            return HeldDescent(float(offsets[start]), clear)
        best = max(best, clear)
    if shortest[-1] < 0.0:
        raise SeparationError(
            f"held {hovering[-1]:.2f} m from another drone's plan (separation {separation_m:g} m, "
            "or no nearer than it is)"
        )
    return HeldDescent(None, float(hovering[-1]))


def hover_clearance_m(
    trajectory: Trajectory,
    point_m: np.ndarray,
    tau_s: float,
    until_tau_s: float,
    others: np.ndarray,
    speed_bound_mps: float,
    dt_s: float = CHECK_DT_S,
) -> float:
    """Lower bound of the distance between a drone hovering at ``point_m`` and the rows
    ``others`` flying ``trajectory`` from show time ``tau_s`` to ``until_tau_s`` (one that will
    not come down: a lost drone in PX4's Hold)."""
    times = np.minimum(np.arange(tau_s, max(until_tau_s, tau_s) + dt_s, dt_s), trajectory.duration_s)
    return float(_hover_samples(trajectory, point_m, times, others, speed_bound_mps * dt_s / 2)[0].min())


def crowding(
    trajectory: Trajectory,
    point_m: np.ndarray,
    tau_s: float,
    until_tau_s: float,
    others: np.ndarray,
    speed_bound_mps: float,
    clearance_m: float,
    as_they_stand: bool = True,
    dt_s: float = CHECK_DT_S,
) -> dict[int, float]:
    """The rows of ``others`` whose plans, from show time ``tau_s`` to ``until_tau_s``, come nearer
    to a drone hovering at ``point_m`` than it must keep (``clearance_m``, or, ``as_they_stand``,
    no nearer than they are now, as ``plan_held_descent`` judges a held drone), each with the
    show time it first does."""
    offsets = np.arange(0.0, max(until_tau_s - tau_s, 0.0) + dt_s, dt_s)
    times = np.minimum(tau_s + offsets, trajectory.duration_s)
    slack = speed_bound_mps * dt_s / 2
    need = clearance_m
    if as_they_stand:
        need = _no_nearer_than_now(trajectory, tau_s, others, point_m, clearance_m, slack)
    first = np.full(len(others), np.inf)
    for lo in range(0, len(times), CHUNK):
        them = trajectory.sample(times[lo : lo + CHUNK])[:, others]
        short = np.linalg.norm(them - point_m, axis=2) - slack - need < 0.0
        hit = short.any(axis=0) & ~np.isfinite(first)
        first[hit] = tau_s + offsets[lo + short[:, hit].argmax(axis=0)]
    return {int(others[i]): float(first[i]) for i in np.flatnonzero(np.isfinite(first))}


def descent_clearance_m(
    trajectory: Trajectory,
    top_m: np.ndarray,
    tau_s: float,
    until_tau_s: float,
    others: np.ndarray,
    speed_bound_mps: float,
    land_mps: float,
    dt_s: float = CHECK_DT_S,
    after_s: float = 0.0,
    ways: tuple = (),
) -> float:
    """Lower bound of the distance between the rows ``others`` flying ``trajectory`` from show time
    ``tau_s`` to ``until_tau_s`` (and ``ways``: ``planner.insertion.Way``, less their margins)
    and a drone coming straight down from ``top_m``, ``after_s`` from then (PX4's failsafe
    holding it first) at ``land_mps`` at least (PX4 lands it: the column below the highest it can
    still be)."""
    offsets = np.arange(0.0, max(until_tau_s - tau_s, 0.0) + dt_s, dt_s)
    times = np.minimum(tau_s + offsets, trajectory.duration_s)
    highest = np.maximum(top_m[2] - land_mps * np.maximum(offsets - after_s, 0.0), 0.0)
    margins = np.array([0.0] * len(others) + [w.margin_m for w in ways])
    worst = np.inf
    for lo in range(0, len(times), CHUNK):
        them = trajectory.sample(times[lo : lo + CHUNK])[:, others]
        if ways:
            them = np.concatenate(
                [them, np.stack([w.at(tau_s + offsets[lo : lo + CHUNK]) for w in ways], axis=1)], axis=1
            )
        horizontal = np.linalg.norm(them[..., :2] - top_m[:2], axis=2)
        above = np.maximum(them[..., 2] - highest[lo : lo + CHUNK, None], 0.0)
        worst = min(worst, float((np.hypot(horizontal, above) - margins).min(initial=np.inf)))
    return worst - speed_bound_mps * dt_s / 2


def _no_nearer_than_now(
    trajectory: Trajectory, tau_s: float, others: np.ndarray, point_m: np.ndarray, clearance_m: float, slack_m: float
) -> np.ndarray:
    """What each of ``others`` must keep from a held drone at ``point_m``: ``clearance_m``, or, for
    one the plan has nearer at show time ``tau_s``, no nearer than that, to within two sampling
    steps' slack (a formation that moves brings a neighbour a hair nearer while the drone waits)."""
    now = np.linalg.norm(trajectory.evaluate(min(tau_s, trajectory.duration_s))[others] - point_m, axis=1)
    return np.minimum(clearance_m, now - 2 * slack_m)


def _hover_samples(
    trajectory: Trajectory,
    point_m: np.ndarray,
    times: np.ndarray,
    others: np.ndarray,
    slack_m: float,
    need_m: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bound on the others' distance to ``point_m`` at each of ``times`` (less ``slack_m``, the
    most a pair closes between samples), each other's least horizontal distance to it, and at
    each of ``times`` the least by which any keeps more than its ``need_m``; in chunks, as a
    long show of many drones is too big to sample at once."""
    hover, short, closest = np.empty(len(times)), np.empty(len(times)), np.full(len(others), np.inf)
    for lo in range(0, len(times), CHUNK):
        them = trajectory.sample(times[lo : lo + CHUNK])[:, others]
        distance = np.linalg.norm(them - point_m, axis=2) - slack_m
        hover[lo : lo + CHUNK] = distance.min(axis=1, initial=np.inf)
        short[lo : lo + CHUNK] = (distance - need_m).min(axis=1, initial=np.inf)
        closest = np.minimum(closest, np.linalg.norm(them[..., :2] - point_m[:2], axis=2).min(axis=0))
    return hover, closest, short


#: A held drone flies out slower than the show, so that PX4 tracks its way closely (m/s).
HELD_EXIT_SPEED_MPS = 1.5


def plan_held_exit(
    trajectory: Trajectory,
    top_m: np.ndarray,
    tau_s: float,
    others: np.ndarray,
    speed_bound_mps: float,
    clearance_m: float,
    limits: Limits,
    lag_s: float,
    ways: tuple = (),
    columns_m: np.ndarray | None = None,
) -> Exit:
    """A way out for a drone held off its plan, hovering at ``top_m`` from show time ``tau_s``,
    whose column is not clear: after ``lag_s`` there (PX4 back in OFFBOARD), straight back to a lane
    behind everyone's remaining plan and down there, or up over everyone first (from where it is,
    or a lane out of its formation); at ``HELD_EXIT_SPEED_MPS`` at most. Every sample keeps
    ``clearance_m`` (what a drone whose position is in doubt needs, beyond the separation) from the
    rows ``others`` flying the rest of ``trajectory`` (or, from one the plan already puts nearer,
    no nearer than it is now, to within two sampling steps' slack: leaving, it only gets further
    from a formation that stands still, where hovering it stays that near),
    from ``ways`` (``planner.insertion.Way``: other ways off the plan, each with its own margin)
    and from the columns below ``columns_m``. Its hole is free for a spare once the way has left
    it. Raises SeparationError when no route tried is clear; ``Exit.min_distance_m`` is the
    closest anyone comes."""
    slow = replace(
        limits, v_xy_mps=min(limits.v_xy_mps, HELD_EXIT_SPEED_MPS), v_z_mps=min(limits.v_z_mps, HELD_EXIT_SPEED_MPS)
    )
    top = np.asarray(top_m, float)
    high = _highest(trajectory, tau_s, others)
    over = max(high, top[2]) + LANES[0] * limits.min_separation_m
    out = top[1] + LANES[0] * limits.min_separation_m  # (out of its formation first, then up)
    routes = []
    for rear in _rears(trajectory, tau_s, others, ways):
        for lane in LANES:
            back = max(rear, top[1]) + lane * limits.min_separation_m
            routes.append([top, [top[0], back, top[2]], [top[0], back, 0.0]])
            routes.append([top, [top[0], top[1], over], [top[0], back, over], [top[0], back, 0.0]])
            routes.append([top, [top[0], out, top[2]], [top[0], out, over], [top[0], back, over], [top[0], back, 0.0]])
    slack = (HELD_EXIT_SPEED_MPS * np.sqrt(2) + speed_bound_mps) * CHECK_DT_S / 2
    need = _no_nearer_than_now(trajectory, tau_s, others, top, clearance_m, slack)
    wait = HoldStage("held drone waits for OFFBOARD", top[None], float(lag_s))
    best = -np.inf
    for route in routes:
        points = np.array(route, float)
        moves = tuple(
            line(f"held drone leaves {n}", a[None], b[None], slow) for n, (a, b) in enumerate(zip(points, points[1:]))
        )
        way = Trajectory((wait, *moves))
        local = np.arange(0.0, way.duration_s + CHECK_DT_S, CHECK_DT_S)
        me = way.sample(local)[:, 0]
        closest = _closest_to_plan(trajectory, me, np.minimum(tau_s + local, trajectory.duration_s), others) - slack
        short = float((closest - need).min(initial=np.inf))  # how far inside what each must keep
        short = min(short, _closest_to_ways(ways, tau_s + local, me) - slack - clearance_m)
        if columns_m is not None and len(columns_m):
            short = min(short, column_distance(me, np.asarray(columns_m, float).reshape(-1, 3)) - slack - clearance_m)
        if short >= 0.0:
            return Exit(float(tau_s), way, float(closest.min(initial=np.inf)))
        best = max(best, short)
    raise SeparationError(
        f"no clear way out from where it is held ({-best:.2f} m short of keeping {clearance_m:.2f} m from another drone's plan, "
        "or no nearer than it is)"
    )


def _rears(trajectory: Trajectory, tau_s: float, others: np.ndarray, ways: tuple) -> list[float]:
    """Where lanes behind everyone begin: the rearmost point of the others' remaining plan, and
    (further back) of the ways off it too: spares wait aloft behind the show."""
    rear = _rearmost(trajectory, tau_s, others)
    end = max((w.tau0_s + w.trajectory.duration_s for w in ways), default=tau_s)  # (each stands at its end after)
    times = np.append(np.arange(tau_s, end, 0.5), end)
    behind = max((float(w.at(times)[:, 1].max()) for w in ways), default=-np.inf)
    return [rear, behind] if behind > rear else [rear]


def _closest_to_ways(ways: tuple, tau_s: np.ndarray, me: np.ndarray) -> float:
    """Least distance from ``me`` (T, 3) at show times ``tau_s`` to any of ``ways``
    (``planner.insertion.Way``), less each way's own margin."""
    return min((float(np.linalg.norm(w.at(tau_s) - me, axis=1).min()) - w.margin_m for w in ways), default=np.inf)


def _highest(trajectory: Trajectory, tau_s: float, others: np.ndarray) -> float:
    """The greatest height any of ``others`` reaches from show time ``tau_s`` on (sampled)."""
    times = np.arange(tau_s, trajectory.duration_s + CHECK_DT_S, CHECK_DT_S)
    high = -np.inf
    for lo in range(0, len(times), CHUNK):
        high = max(high, float(trajectory.sample(times[lo : lo + CHUNK])[:, others, 2].max(initial=-np.inf)))
    return high


def _closest_to_plan(trajectory: Trajectory, me: np.ndarray, times: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Each of the rows ``others``' least distance to ``me`` (T, 3) over the T show ``times``, in chunks."""
    closest = np.full(len(others), np.inf)
    for lo in range(0, len(times), CHUNK):
        them = trajectory.sample(times[lo : lo + CHUNK])[:, others]
        closest = np.minimum(closest, np.linalg.norm(them - me[lo : lo + CHUNK, None], axis=2).min(axis=0))
    return closest
