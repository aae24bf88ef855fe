"""A spare drone taking over a hole in the show, arriving on the hole's own path.

The spare flies from where it waits (on the ground, or dark at the staging layer) to the hole's
position, velocity and acceleration at a join time; from then on it flies the hole's trajectory,
which is already certified. A spare on the ground first climbs straight up to the staging layer
(it does not move sideways before it is off the ground), then comes in straight, or by a lane
behind everyone's plan to meet the hole from behind, waits there as long as the join time
leaves, and meets the hole on Ruckig's time-optimal jerk-limited state-to-state profile, turned
into exact per-drone cubics (Ruckig's profiles have constant jerk between switching times).

Each candidate join time, earliest first, is checked in continuous time: at samples every
``CHECK_DT_S`` with the most the pair can close between samples taken off the distance, against
every other slot's plan, the hole's own path until its drone has left it, other drones' ways
(a failed drone's exit, other insertions) and the columns below drones out of control.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError
from ruckig import Trajectory as RuckigTrajectory

from planner.assignment import assign
from planner.descent import column_distance
from planner.errors import SeparationError
from planner.geofence import Geofence, fence_clearance_m
from planner.limits import Limits
from planner.trajectory import HoldStage, LineStage, PolyStage, Trajectory
from planner.transition import line

CHECK_DT_S = 0.05
#: Join times tried, this far apart, up to ``horizon_s`` after the spare could set off.
JOIN_STEP_S = 0.25
HORIZON_S = 60.0
#: Lanes tried behind the rearmost point of anyone's plan, and (for a way aloft) beside the
#: outermost, in separations.
LANES = (2.0, 3.0)
SIDE_LANE = 1.5
#: Ruckig's limits are per axis: these shares of the show's limits keep the norms within them.
XY_SHARE, XYZ_SHARE = 1 / np.sqrt(2), 1 / np.sqrt(3)


@dataclass(frozen=True)
class Way:
    """A drone's way that is not on the show's trajectory: ``trajectory`` (one drone) flown from
    show time ``tau0_s``, standing at its start before (or flying ``before``: a spare setting off
    from its way aloft) and at its end after; kept ``margin_m`` further than the separation from
    (a drone whose position is in doubt)."""

    tau0_s: float
    trajectory: Trajectory
    margin_m: float = 0.0
    before: Way | None = None
    label: str = "a drone off the plan"  # (what a refusal names)

    def at(self, tau_s: np.ndarray) -> np.ndarray:
        """Positions at show times ``tau_s``: (T, 3)."""
        tau_s = np.asarray(tau_s, float)
        local = np.clip(tau_s - self.tau0_s, 0.0, self.trajectory.duration_s)
        out = _sample(self.trajectory, local)
        if self.before is not None and (early := tau_s < self.tau0_s).any():
            out[early] = self.before.at(tau_s[early])
        return out


@dataclass(frozen=True)
class Insertion:
    slot: int  # the hole's row on the show trajectory
    depart_tau_s: float  # show time the spare sets off from where it waits
    join_tau_s: float  # show time it is on the hole's path, with its velocity and acceleration
    trajectory: Trajectory  # one drone, from depart_tau_s to join_tau_s
    min_distance_m: float  # certified lower bound against everyone else

    @property
    def way(self) -> Way:
        return Way(self.depart_tau_s, self.trajectory)


def plan_insertion(
    show: Trajectory,
    slot: int,
    start_m: np.ndarray,
    depart_tau_s: float,
    others: np.ndarray,
    limits: Limits,
    speed_bound_mps: float,
    lift_m: float,
    hole_free_tau_s: float | None = None,
    ways: tuple[Way, ...] = (),
    columns_m: np.ndarray | None = None,
    horizon_s: float = HORIZON_S,
    until_tau_s: float | None = None,
    start_vel_mps: np.ndarray | None = None,
    start_acc_mps2: np.ndarray | None = None,
) -> Insertion:
    """The earliest certified insertion of a spare standing at ``start_m`` into ``slot``, setting
    off at show time ``depart_tau_s``. ``others`` are the slots flown by everyone else (their
    speed bounded by ``speed_bound_mps``); the hole's own path is taken by its failed drone until
    ``hole_free_tau_s``; ``ways`` are drones off the show's trajectory, ``columns_m`` the tops of
    columns (down to the ground) kept clear. A spare below ``lift_m`` climbs to it first; it then
    comes in straight, or (where that is not clear) by a lane behind everyone's plan, from which
    it meets the hole head-on from behind. After the join the hole's path keeps clear of the
    ways and columns too, up to ``until_tau_s`` (the show's return, planned clear of them; the
    spare must join before it). A spare still moving at ``depart_tau_s`` (``start_vel_mps``,
    ``start_acc_mps2``: on its way aloft) meets the hole from that state, or stops first and
    comes in from there. Raises SeparationError if no join time up to ``horizon_s`` later (nor
    by ``until_tau_s``) passes."""
    sep = limits.min_separation_m
    start = np.asarray(start_m, float)
    current = [np.zeros(3) if x is None else np.asarray(x, float) for x in (start_vel_mps, start_acc_mps2)]
    brake = _brake(start, *current, limits) if any(np.abs(x).max() > 1e-6 for x in current) else None
    rest = start if brake is None else brake.end_m[0]
    lifted = np.array([rest[0], rest[1], max(rest[2], lift_m)])
    end_tau = min(depart_tau_s + horizon_s, show.duration_s, np.inf if until_tau_s is None else until_tau_s)
    if end_tau <= depart_tau_s + JOIN_STEP_S:
        raise SeparationError(
            f"no time for a way in to slot {slot + 1}: it could set off at show time {depart_tau_s:.1f} s, "
            f"the formations end at {end_tau:.1f} s"
        )
    # Everything the candidates are checked against, sampled once on one grid of show times.
    grid = np.arange(depart_tau_s, end_tau + CHECK_DT_S, CHECK_DT_S)
    clear_of = _Obstacles(show, slot, others, grid, hole_free_tau_s, ways, columns_m)
    rear = float(clear_of.others[..., 1].max(initial=lifted[1]))
    margin = (limits.top_speed_mps + speed_bound_mps) * CHECK_DT_S / 2
    best = (-np.inf, "")
    # Straight up to the staging layer first (a drone on the ground does not move sideways: a
    # slanted takeoff lagged its plan), then straight in, or by a lane behind everyone.
    climb = (line("spare climbs", rest[None], lifted[None], limits),) if lifted[2] > rest[2] + 1e-6 else ()
    climb = climb if brake is None else (brake, *climb)
    for join in np.arange(depart_tau_s + JOIN_STEP_S, end_tau, JOIN_STEP_S):
        target = [show.evaluate(float(join), d)[slot] for d in (0, 1, 2)]
        # A moving spare above the staging layer first tries to meet the hole from its state.
        routes = [None] if brake is not None and len(climb) == 1 else []
        routes += [[]]
        for lane in LANES:
            back = max(rear, target[0][1]) + lane * sep
            behind = np.array([target[0][0], back, target[0][2]])
            routes += [[behind], [np.array([rest[0], back, lifted[2]]), behind]]
        for route in routes:
            if route is None:
                approach = _approach(start, target, limits, current, join - depart_tau_s)
                if approach is None:
                    continue
                way = Trajectory((approach,))
            else:
                points = [lifted, *route]
                moves = climb + tuple(line("spare moves", a[None], b[None], limits) for a, b in zip(points, points[1:]))
                if join - depart_tau_s < sum(m.duration_s for m in moves):
                    continue
                approach = _approach(points[-1], target, limits)
                if approach is None:
                    break
                slack = join - depart_tau_s - sum(m.duration_s for m in moves) - approach.duration_s
                if slack < 0:
                    continue
                wait = HoldStage("spare waits", points[-1][None], float(slack))
                way = Trajectory((*moves, wait, approach))
            n = int(round((join - depart_tau_s) / CHECK_DT_S)) + 1
            me = _sample(way, np.minimum(grid[:n] - depart_tau_s, way.duration_s))
            # After the join it flies the hole's path: that must keep clear of the ways still flown.
            gap, what = min(clear_of.distance(me), clear_of.hole_after(n - 1))
            if gap - margin >= sep:
                return Insertion(slot, depart_tau_s, float(join), way, gap - margin)
            best = max(best, (gap - margin, what))
    window = f"by show time {end_tau:.1f} s"
    raise SeparationError(
        f"no certified way in for slot {slot + 1} {window} (closest {best[0]:.2f} m, to {best[1]}; separation {sep:g} m)"
        if np.isfinite(best[0])
        else f"no way in for slot {slot + 1} {window} that the limits allow"
    )


#: Waiting spots behind the show: this many separations behind the rearmost anyone flies, and
#: this many apart.
WAIT_BEHIND, WAIT_APART = 2.0, 2.0


def waiting_spots(
    show: Trajectory,
    holds_s: list[tuple[float, float]],
    separation_m: float,
    lift_m: float,
    fence: Geofence | None = None,
    fence_margin_m: float = 0.0,
) -> np.ndarray:
    """Where spares may wait aloft, dark, near every formation yet clear of the whole show: on a
    line behind the rearmost point anyone flies (the ground grid included), at the formations'
    middle height, across their width (drones idle at the staging layer, ``lift_m``, not
    counted); (K, 3), the first ones spread furthest apart (a spare takes the first free one). A
    spare waiting there reaches a hole from behind, where the staging layer above its ground spot
    beside the grid was up to the show's width and height away. Within ``fence_margin_m`` of
    ``fence`` (the in-flight fence's room) a spot comes forward, to a separation behind the
    rearmost point at most, or is left out."""
    times = np.arange(0.0, show.duration_s + 0.25, 0.25)
    rear = max(float(show.sample(times[lo : lo + 64])[..., 1].max()) for lo in range(0, len(times), 64))
    if not holds_s:
        return np.empty((0, 3))
    held = np.concatenate([show.sample(np.linspace(a, b, 5)).reshape(-1, 3) for a, b in holds_s])
    shown = held[held[:, 2] > lift_m + 0.5]
    held = shown if len(shown) else held
    xs = np.arange(held[:, 0].min(), held[:, 0].max() + 1e-9, WAIT_APART * separation_m)
    xs += (held[:, 0].max() - xs[-1]) / 2  # centred on the formations' width
    order = [int(np.argmin(np.abs(xs - np.median(held[:, 0]))))]
    while len(order) < len(xs):  # farthest first: however many spares come, they spread
        gaps = np.min(np.abs(xs[:, None] - xs[order][None]), axis=1)
        order.append(int(np.argmax(gaps)))
    height = float(np.median(held[:, 2]))
    if fence is not None:
        height = min(height, fence.max_altitude_m - fence_margin_m)
    spots = np.column_stack([xs, np.full(len(xs), rear + WAIT_BEHIND * separation_m), np.full(len(xs), height)])[order]
    if fence is None:
        return spots
    keep = np.zeros(len(spots), dtype=bool)
    for forward in np.arange(0.0, (WAIT_BEHIND - 1.0) * separation_m + 1e-9, 0.25)[::-1]:  # as far back as allowed
        pulled = spots - [0.0, (WAIT_BEHIND - 1.0) * separation_m - forward, 0.0]
        inside = ~keep & (fence_clearance_m(pulled, fence) >= fence_margin_m)
        spots[inside], keep = pulled[inside], keep | inside
    return spots[keep]


def side_lanes_x(show: Trajectory, separation_m: float) -> tuple[float, float]:
    """The ``x`` of a lane either side of everything anyone flies in ``show``, ``SIDE_LANE``
    separations out: a spare on its way aloft whose way straight back would cross the
    formations' plane as they form goes round their end."""
    times = np.arange(0.0, show.duration_s + 0.5, 0.5)
    xs = [show.sample(times[lo : lo + 64])[..., 0] for lo in range(0, len(times), 64)]
    lane = SIDE_LANE * separation_m
    return min(float(x.min()) for x in xs) - lane, max(float(x.max()) for x in xs) + lane


@dataclass(frozen=True)
class Aloft:
    """A spare's own way beside the show, flown on show time from 0: up to the staging layer
    above its spot as the show takes off, then (given a waiting spot) back and over to it, where
    it hovers dark, and down again as the show lands."""

    way: Way
    min_distance_m: float  # certified lower bound against every slot's plan and the ways given

    @property
    def hover_m(self) -> np.ndarray:
        """Where it waits."""
        return next(s for s in self.way.trajectory.stages if isinstance(s, HoldStage)).pos_m[0]


def plan_aloft(
    show: Trajectory,
    spot_m: np.ndarray,
    lift_m: float,
    landing_tau_s: float,
    limits: Limits,
    climb_limits: Limits,
    speed_bound_mps: float,
    ways: tuple[Way, ...] = (),
    wait_m: np.ndarray | None = None,
    rise_m: float = 0.0,
    fence: Geofence | None = None,
    fence_margin_m: float = 0.0,
    side_x_m: float | None = None,
) -> Aloft:
    """The way of a spare standing at ``spot_m`` that waits aloft: it climbs (``climb_limits``,
    the show's takeoff) to ``lift_m`` from show time 0, then (given ``wait_m``, a
    ``waiting_spots`` spot) ``rise_m`` higher (spares beside the grid pass over each other's spots
    at heights of their own), straight back beside the grid and across to ``wait_m``, keeping ``fence_margin_m`` inside ``fence`` (the
    in-flight fence's room at show speeds), or stays there, above its spot; it hovers, and from
    ``landing_tau_s`` comes straight down. With ``side_x_m`` it goes out sideways to that ``x``
    first and back there (round the formations' end, where straight back would cross their
    plane as they form). Certified like a way in against every slot of
    ``show`` and ``ways`` (other spares aloft); raises SeparationError where it comes within the
    separation. A spare aloft joins a hole in the time its way in takes, without PX4's spool-up
    or the climb."""
    sep = limits.min_separation_m
    spot = np.asarray(spot_m, float)
    lifted = spot + [0.0, 0.0, lift_m]
    points = [spot, lifted]
    if wait_m is not None:  # up, back beside the grid, across to the spot behind the show
        wait, high = np.asarray(wait_m, float), lifted + [0.0, 0.0, rise_m]
        points += [high] if rise_m > 0 else []
        if side_x_m is not None:
            points.append(np.array([side_x_m, spot[1], high[2]]))
        points += [np.array([points[-1][0], wait[1], high[2]]), wait]
    moves = [line("spare climbs to wait aloft", spot[None], lifted[None], climb_limits)]
    moves += [line("spare flies to wait aloft", a[None], b[None], limits) for a, b in zip(points[1:], points[2:])]
    stay = points[-1]
    down = line("spare lands with the show", stay[None], (stay * [1, 1, 0])[None], limits)
    hover = HoldStage("spare waits aloft", stay[None], max(landing_tau_s - sum(m.duration_s for m in moves), 0.0))
    trajectory = Trajectory((*moves, hover, down))
    grid = np.arange(0.0, min(trajectory.duration_s, show.duration_s) + CHECK_DT_S, CHECK_DT_S)
    clear_of = _Obstacles(show, 0, np.arange(show.drones), grid, None, ways, None)
    margin = (limits.top_speed_mps + speed_bound_mps) * CHECK_DT_S / 2
    me = _sample(trajectory, grid)
    gap, what = clear_of.distance(me)
    bound = gap - margin
    if bound < sep:
        raise SeparationError(f"waiting aloft it would pass {bound:.2f} m from {what} (separation {sep:g} m)")
    inside = float(fence_clearance_m(me, fence).min()) if fence is not None and wait_m is not None else np.inf
    if inside < fence_margin_m:
        raise SeparationError(
            f"waiting aloft it would come {inside:.2f} m from the fence (to keep {fence_margin_m:.1f} m)"
        )
    return Aloft(Way(0.0, trajectory), bound)


class _Obstacles:
    """Positions of everything a spare must keep clear of, on a grid of show times."""

    def __init__(self, show, slot, others, grid, hole_free_tau_s, ways, columns_m) -> None:
        everyone = show.sample(np.minimum(grid, show.duration_s))
        self.others, self.hole = everyone[:, others], everyone[:, slot]
        self.hole_taken = grid < (hole_free_tau_s if hole_free_tau_s is not None else -np.inf)
        self.ways = np.stack([w.at(grid) for w in ways], axis=1) if ways else np.empty((len(grid), 0, 3))
        self.way_margins = np.array([w.margin_m for w in ways])
        self.way_labels = [w.label for w in ways]
        self.columns = np.empty((0, 3)) if columns_m is None else np.asarray(columns_m, float).reshape(-1, 3)

    def distance(self, me: np.ndarray) -> tuple[float, str]:
        """Least distance from ``me`` (T, 3, at the grid's first T times) to every obstacle, and
        what that is."""
        rows = slice(0, len(me))
        found = [
            (float(np.linalg.norm(self.others[rows] - me[:, None], axis=2).min(initial=np.inf)), "another drone's plan")
        ]
        if self.ways.shape[1]:
            gaps = (np.linalg.norm(self.ways[rows] - me[:, None], axis=2) - self.way_margins).min(axis=0)
            found.append((float(gaps.min()), self.way_labels[int(np.argmin(gaps))]))
        taken = self.hole_taken[rows]
        if taken.any():
            found.append(
                (float(np.linalg.norm(self.hole[rows][taken] - me[taken], axis=1).min()), "the hole's own drone")
            )
        if len(self.columns):
            found.append((column_distance(me, self.columns), "the column below a drone out of control"))
        return min(found)

    def hole_after(self, first: int) -> tuple[float, str]:
        """Least distance from the hole's path, from grid row ``first`` on, to the other ways and
        the columns (a lost drone hovers where its slot was), and what that is."""
        found = [(np.inf, "")]
        if self.ways.shape[1]:
            gaps = (np.linalg.norm(self.ways[first:] - self.hole[first:, None], axis=2) - self.way_margins).min(axis=0)
            found.append((float(gaps.min()), self.way_labels[int(np.argmin(gaps))]))
        if len(self.columns):
            found.append((column_distance(self.hole[first:], self.columns), "the column below a drone out of control"))
        gap, what = min(found)
        return gap, f"the hole's path after the join to {what}"


#: The least share of the limits an axis gets when they are shared out along a move.
MIN_SHARE = 0.05


def _per_axis(limits: Limits, direction: np.ndarray | None = None) -> tuple[list[float], list[float], list[float]]:
    """Ruckig's per-axis velocity, acceleration and jerk limits within the show's (norm) limits:
    shared out along ``direction`` (each axis its share of the move, every share at least
    MIN_SHARE; their squares sum to one, so the norms stay within the limits), or evenly."""
    if direction is None:
        xy, xyz = np.full(2, XY_SHARE), np.full(3, XYZ_SHARE)
    else:
        d = np.maximum(np.abs(direction) / max(float(np.linalg.norm(direction)), 1e-9), MIN_SHARE)
        xy, xyz = d[:2] / np.linalg.norm(d[:2]), d / np.linalg.norm(d)
    return (
        [*(limits.v_xy_mps * xy), limits.v_z_mps],
        (limits.a_mps2 * xyz).tolist(),
        (limits.j_mps3 * xyz).tolist(),
    )


def _approach(
    start_m: np.ndarray,
    target: list[np.ndarray],
    limits: Limits,
    current: list[np.ndarray] | None = None,
    duration_s: float | None = None,
) -> PolyStage | None:
    """Ruckig's time-optimal profile from rest at ``start_m`` (or at its ``current`` velocity and
    acceleration) to the hole's position, velocity and acceleration (``target``), as exact
    cubics; with ``duration_s``, one taking exactly that long. None where the limits cannot meet
    that state (or a moving start is beyond the axes' shares of them). The limits are shared out
    among the axes along the move, or evenly, whichever is quicker: evenly, a move along one axis
    gets 71 % of the speed and 58 % of the acceleration."""
    vel, acc = current if current is not None else (np.zeros(3), np.zeros(3))
    inp = InputParameter(3)
    inp.current_position = start_m.tolist()
    inp.current_velocity, inp.current_acceleration = vel.tolist(), acc.tolist()
    inp.target_position, inp.target_velocity, inp.target_acceleration = (x.tolist() for x in target)
    if duration_s is not None:
        inp.minimum_duration = float(duration_s)
    best = None
    for direction in (target[0] - start_m, None):
        v_max, a_max, j_max = _per_axis(limits, direction)
        if any(
            (np.abs(x) > np.asarray(m) + 1e-9).any()
            for x, m in ((target[1], v_max), (target[2], a_max), (vel, v_max), (acc, a_max))
        ):
            continue  # the hole (or the spare) moves too fast there to be met within these
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = v_max, a_max, j_max
        out = RuckigTrajectory(3)
        try:
            result = Ruckig(3).calculate(inp, out)
        except RuckigError:  # e.g. accelerating there, it would pass the velocity limit whatever it does
            continue
        if result != Result.Working or (duration_s is not None and out.duration > duration_s + 1e-6):
            continue
        if best is None or out.duration < best.duration:
            best = out
    return None if best is None else _as_cubics(best)


def _brake(start_m: np.ndarray, vel: np.ndarray, acc: np.ndarray, limits: Limits) -> PolyStage:
    """Ruckig's quickest stop from a spare's moving state, along the line it moves on (its way
    aloft is straight lines: the limits shared out along it keep every norm within them)."""
    along = vel if np.abs(vel).max() > 1e-6 else acc
    d = np.maximum(np.abs(along) / float(np.linalg.norm(along)), 1e-6)
    inp = InputParameter(3)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = start_m.tolist(), vel.tolist(), acc.tolist()
    inp.target_velocity, inp.target_acceleration = [0.0] * 3, [0.0] * 3
    inp.max_velocity = [limits.v_xy_mps, limits.v_xy_mps, limits.v_z_mps]  # (it only slows)
    inp.max_acceleration, inp.max_jerk = (limits.a_mps2 * d).tolist(), (limits.j_mps3 * d).tolist()
    out = RuckigTrajectory(3)
    Ruckig(3).calculate(inp, out)
    return _as_cubics(out, "spare stops")


def _as_cubics(profile: RuckigTrajectory, name: str = "spare joins") -> PolyStage:
    """A Ruckig trajectory as one drone's piecewise cubics, breaking at every axis' switches."""
    breaks = {0.0, profile.duration}
    for axis in profile.profiles[0]:
        breaks.update(np.cumsum(axis.t).tolist())
    times = np.array(sorted(b for b in breaks if 0.0 <= b <= profile.duration))
    times = times[np.concatenate([[True], np.diff(times) > 1e-9])]
    coeffs = []
    for t0, t1 in zip(times[:-1], times[1:]):
        p, v, a = (np.array(x) for x in profile.at_time(t0))
        a_mid = np.array(profile.at_time(0.5 * (t0 + t1))[2])
        jerk = (a_mid - a) / (0.5 * (t1 - t0))
        coeffs.append([p, v, a / 2, jerk / 6])
    return PolyStage(name, times[None], np.array(coeffs)[None])


def _sample(trajectory: Trajectory, local_s: np.ndarray) -> np.ndarray:
    """One drone's positions at times ``local_s`` into ``trajectory``: (T, 3)."""
    local_s = np.asarray(local_s, float)
    out = np.empty((len(local_s), 3))
    starts = trajectory.starts_s
    stage_of = np.clip(np.searchsorted(starts, local_s, side="right") - 1, 0, len(trajectory.stages) - 1)
    for k, stage in enumerate(trajectory.stages):
        rows = np.flatnonzero(stage_of == k)
        if not len(rows):
            continue
        t = local_s[rows] - starts[k]
        if isinstance(stage, PolyStage):
            out[rows] = stage.at(np.zeros(len(rows), dtype=np.intp), t)
        elif isinstance(stage, LineStage):
            out[rows] = stage.start_m[0] + stage.profile.evaluate(t)[:, None] * stage.delta_m[0]
        else:
            out[rows] = stage.evaluate(0.0)[0]
    return out


def _scaled(limits: Limits) -> np.ndarray:
    """Per-axis factors turning metres into seconds at the show's speeds (horizontal and
    vertical legs flown at once): a time, in the place of the distance the assignment squares."""
    return np.array([1 / limits.v_xy_mps, 1 / limits.v_xy_mps, 1 / limits.v_z_mps])


def choose_spares(
    show: Trajectory, holes: list[int], spares_m: np.ndarray, tau_s: float, limits: Limits
) -> dict[int, int]:
    """Which spare takes which hole when several open at once: the assignment (the planner's
    Hungarian family) minimising the summed squared time for each spare to reach its hole's
    place at ``tau_s``, a spare per hole while they last. Returns hole slot -> spare row."""
    if not holes or not len(spares_m):
        return {}
    scale = _scaled(limits)
    targets = show.evaluate(min(tau_s, show.duration_s))[holes] * scale
    spares = np.asarray(spares_m, float) * scale
    if len(spares) >= len(holes):
        a = assign(spares, targets)
        return {holes[int(h)]: r for r, h in enumerate(a.goal_of_drone) if h >= 0}
    a = assign(targets, spares)
    return {holes[h]: int(r) for h, r in enumerate(a.goal_of_drone) if r >= 0}


def spares_in_order(
    show: Trajectory, holes: list[int], spares_m: np.ndarray, tau_s: float, limits: Limits, fallbacks: int
) -> dict[int, list[int]]:
    """Each hole's spares to try, in turn: its optimal one (``choose_spares``), then up to
    ``fallbacks`` of those nobody's choice took, quickest there first (the choice's times are
    straight lines, blind to what may refuse a way in: a neighbour in the way, a spare still on
    its way aloft). Holes without a spare are left out."""
    choice = choose_spares(show, holes, spares_m, tau_s, limits)
    free = np.array([r for r in range(len(spares_m)) if r not in set(choice.values())], dtype=int)
    scale = _scaled(limits)
    targets = show.evaluate(min(tau_s, show.duration_s)) * scale
    spares = np.asarray(spares_m, float).reshape(-1, 3)[free] * scale
    order = {}
    for j, r in choice.items():
        times = np.linalg.norm(spares - targets[j], axis=1)
        order[j] = [r, *free[np.argsort(times)][:fallbacks].tolist()]
    return order
