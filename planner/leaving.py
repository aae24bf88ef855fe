"""A drone leaving the show: out of the formation away from the audience, down a clear lane.

The drone keeps flying its own certified path until its next moment of rest on it (a hold, or the
staging layer), so it never brakes across a neighbour's way. From there it goes straight down if
nothing comes below it, or else flies straight back (+y, away from the audience) to a lane behind
every other drone's remaining plan and straight down there. The exit is checked against every other drone's remaining plan in
continuous time: at samples every ``dt``, with the most the pair can close between samples (both
speed bounds times half the step) taken off the distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.errors import SeparationError
from planner.limits import Limits
from planner.trajectory import PolyStage, Trajectory
from planner.transition import line

#: Show time searched ahead for the leaving drone's next rest, seconds.
REST_SEARCH_S = 60.0
CHECK_DT_S = 0.05
#: Lanes tried, in separations behind the rearmost point of anyone's remaining plan.
LANES = (2.0, 3.0, 5.0)


@dataclass(frozen=True)
class Exit:
    leave_tau_s: float  # show time the drone leaves its path (at rest there)
    trajectory: Trajectory  # one drone: back to the lane, then down
    min_distance_m: float  # certified lower bound against everyone else

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


def _next_rest(trajectory: Trajectory, drone: int, tau_s: float) -> float:
    """The first show time at or after ``tau_s`` when the drone stands still on its path."""
    times = np.arange(tau_s, min(tau_s + REST_SEARCH_S, trajectory.duration_s) + CHECK_DT_S, CHECK_DT_S)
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
    trajectory: Trajectory, drone: int, tau_s: float, others: np.ndarray, limits: Limits, speed_bound_mps: float
) -> Exit:
    """The exit of ``drone`` asked at show time ``tau_s``, certified against the rows ``others``
    flying the rest of ``trajectory``; ``speed_bound_mps`` bounds their speed (the show's limits
    report). Raises SeparationError when no lane tried is clear."""
    sep = limits.min_separation_m
    leave = _next_rest(trajectory, drone, tau_s)
    start = trajectory.evaluate(leave)[drone]
    rear = _rearmost(trajectory, leave, others)
    routes = [(start, start * [1, 1, 0])]  # straight down, where nothing comes below it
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
        bound = _certify(trajectory, exit_traj, leave, others, speed_bound_mps, limits)
        if bound >= sep:
            return Exit(leave, exit_traj, bound)
        best = max(best, bound)
    raise SeparationError(
        f"drone {drone}: no clear way out of the show (closest {best:.2f} m to another drone's plan, separation {sep:g} m)"
    )


def _certify(
    show: Trajectory, exit_traj: Trajectory, leave: float, others: np.ndarray, others_speed: float, limits: Limits
) -> float:
    """Lower bound of the distance between the exit and every other drone over the exit."""
    dt = CHECK_DT_S
    times = np.arange(0.0, exit_traj.duration_s + dt, dt)
    mine_speed = limits.top_speed_mps
    worst = np.inf
    for t in times:
        me = exit_traj.evaluate(t)[0]
        them = show.evaluate(min(leave + t, show.duration_s))[others]
        d = float(np.linalg.norm(them - me, axis=1).min(initial=np.inf))
        worst = min(worst, d - (mine_speed + others_speed) * dt / 2)
    return worst


def column_clearance_m(
    trajectory: Trajectory,
    top_m: np.ndarray,
    tau_s: float,
    window_s: float,
    others: np.ndarray,
    speed_bound_mps: float,
    dt_s: float = CHECK_DT_S,
) -> float:
    """Lower bound of the distance between the rows ``others`` flying ``trajectory`` from show
    time ``tau_s`` for ``window_s`` and the vertical column below ``top_m`` (a drone held off its
    plan, coming straight down at its own pace: every point of the column, at every instant)."""
    worst = np.inf
    for tau in np.arange(tau_s, tau_s + window_s + dt_s, dt_s):
        them = trajectory.evaluate(min(tau, trajectory.duration_s))[others]
        above = np.maximum(them[:, 2] - top_m[2], 0.0)
        d = np.hypot(np.linalg.norm(them[:, :2] - top_m[:2], axis=1), above)
        worst = min(worst, float(d.min(initial=np.inf)) - speed_bound_mps * dt_s / 2)
    return worst
