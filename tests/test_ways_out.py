"""Ways off the plan, as planned: pause/resume warps, the way down after an abort, a drone leaving.

Each is checked against an independent brute force: positions sampled at 1 kHz, derivatives by
finite differences, distances between every pair.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHOWS
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from fleet import ways_out
from fleet.clock import Leg
from planner.descent import COLUMN_DT_S, plan_descent
from planner.errors import SeparationError
from planner.ground import ground_grid
from planner.leaving import plan_exit
from planner.limits import Limits
from planner.show import plan_show
from planner.spec import load_spec
from planner.warp import Warp, plan_pause, plan_resume


@pytest.fixture(scope="module")
def digits():
    return plan_show(load_spec(SHOWS / "numbers.toml"))


@pytest.fixture(scope="module")
def butterfly():
    return plan_show(load_spec(SHOWS / "butterfly.toml"))


def _closest_on_the_way_out(show, out, others: np.ndarray, dt: float = 0.01) -> float:
    """The closest any of ``others``, flying the rest of the show, comes to a drone on its way
    out ``out``, sampled every ``dt``."""
    times = np.arange(0.0, out.duration_s, dt)
    ends = np.minimum(out.leave_tau_s + times, show.duration_s)
    return min(
        np.linalg.norm(show.trajectory.evaluate(e)[others] - out.trajectory.evaluate(t)[0], axis=1).min()
        for t, e in zip(times, ends)
    )


def _flown(leg: Leg, slots: list[int], t0: float, t1: float, dt: float = 1e-3) -> np.ndarray:
    times = np.arange(t0, t1, dt)
    return times, np.stack([leg.kinematics(t, slots)[0] for t in times])


@settings(max_examples=6, deadline=None)
@given(st.floats(0.5, 52.0))
def test_pause_and_resume_stay_on_the_path_within_the_limits(digits, t_cmd):
    leg = Leg(digits.trajectory)
    ramp, _ = plan_pause(digits.trajectory, digits.limits, leg.warp, t_cmd)
    paused = leg.warped(leg.warp.then(ramp))
    back, _ = plan_resume(digits.trajectory, digits.limits, paused.warp, ramp.t1_s + 1.0)
    resumed = paused.warped(paused.warp.then(back))
    slots = list(range(digits.drones))
    dt = 1e-3
    times, pos = _flown(resumed, slots, max(ramp.t0_s - 0.2, 0.0), back.t1_s + 0.2, dt)
    acc = np.diff(pos, 2, axis=0) / dt**2
    # Within the show's acceleration limit (finite differences smooth the corners by ~j dt).
    assert np.linalg.norm(acc, axis=2).max() <= digits.limits.a_mps2 * 1.01 + 1e-3
    # Still while paused, and every position is one the plan visits: separation kept by construction.
    still = (times > ramp.t1_s + 0.01) & (times < back.t0_s - 0.01)
    assert np.abs(pos[still] - pos[still][0]).max() < 1e-9
    taus = np.array([resumed.state(t)[0] for t in times[::50]])
    planned = np.stack([digits.trajectory.evaluate(min(max(tau, 0), digits.duration_s)) for tau in taus])
    assert np.allclose(planned, pos[::50], atol=1e-9)
    # Resuming hands back the show at full rate: the rest is the plan, shifted by the pause.
    assert resumed.state(back.t1_s + 1.0)[1] == 1.0


def test_a_pause_starting_while_braking_hard_waits_until_it_can_keep_the_limits(digits):
    move = next(p for p in digits.phases if p.name == "to one")
    # The last second of a move: its drones decelerate at the limit, so slowing the clock then
    # would add to it. The stop starts after, within the limits.
    ramp, maxima = plan_pause(digits.trajectory, digits.limits, Warp(), move.end_s - 0.8)
    assert maxima["a_mps2"] <= digits.limits.a_mps2 * (1 + 1e-6)
    assert ramp.t0_s >= move.end_s - 0.8


@settings(max_examples=15, deadline=None)
@given(st.integers(2, 25), st.integers(0, 10_000))
def test_the_way_down_is_certified_and_lands_on_distinct_free_slots(n, seed):
    rng = np.random.default_rng(seed)
    limits = Limits(min_separation_m=1.5)
    slots = ground_grid(n + 4, 2.5, None, (0.0, 0.0))
    # Drones in the sky, at least the separation apart, some in shared columns.
    pts = []
    while len(pts) < n:
        p = rng.uniform([-10, -3, 8], [10, 3, 30])
        if rng.random() < 0.3 and pts:
            p[:2] = pts[-1][:2] + rng.normal(0, 0.05, 2)
        if all(np.linalg.norm(p - q) >= 1.6 for q in pts):
            pts.append(p)
    start = np.array(pts)
    down = plan_descent(start, slots, 6.0, limits)
    assert down.report.ok and down.report.min_distance_m >= 1.5
    ends = down.trajectory.evaluate(down.duration_s)
    assert np.allclose(ends[:, 2], 0.0) and len(set(down.slot_of_row.tolist())) == n
    assert np.allclose(ends, slots[down.slot_of_row], atol=1e-9)
    times = np.arange(0.0, down.duration_s, 0.01)
    sampled = min(pdist(down.trajectory.evaluate(t)).min() for t in times)
    assert sampled >= down.report.min_distance_m - 1e-9  # the certificate never overstates


def test_aborts_throughout_the_digits_show_are_certified(digits):
    leg = Leg(digits.trajectory)
    for t in np.linspace(1.0, digits.duration_s - 1.0, 8):
        paused, _ = ways_out.paused(leg, digits, float(t))
        down, text = ways_out.way_down(paused, digits, list(range(digits.drones)), float(t))
        assert "certified" in text
        times, pos = _flown(down, list(range(digits.drones)), float(t), down.start_s + down.trajectory.duration_s, 0.02)
        closest = min(pdist(p).min() for p in pos)
        assert closest >= digits.limits.min_separation_m - 1e-6, t
        end = down.kinematics(down.start_s + down.trajectory.duration_s, list(range(digits.drones)))[0]
        assert np.allclose(end[:, 2], 0.0, atol=1e-9) and pdist(end[:, :2]).min() >= digits.limits.min_separation_m


def test_a_drone_leaving_the_1_misses_everyone_by_the_separation(digits):
    hold = next(p for p in digits.phases if p.name == "one")
    top = int(np.argmax(digits.trajectory.evaluate(hold.start_s)[:, 2]))  # the top of the '1': others below
    others = np.array([k for k in range(digits.drones) if k != top])
    speed = digits.limits.top_speed_mps
    out = plan_exit(digits.trajectory, top, hold.start_s + 0.2, others, digits.limits, speed)
    assert out.leave_tau_s == pytest.approx(hold.start_s + 0.2)  # at rest in a hold: leaves at once
    assert len(out.trajectory.stages) == 2  # not straight down onto the drones below it: back, then down
    closest = _closest_on_the_way_out(digits, out, others)
    assert closest >= max(out.min_distance_m, digits.limits.min_separation_m) - 1e-9
    assert out.trajectory.evaluate(out.duration_s)[0, 2] == pytest.approx(0.0)


def test_a_drone_leaving_keeps_clear_of_the_column_below_a_drone_out_of_control(digits):
    """The '1''s top drone leaves back to a lane and down; a drone out of control (lost, say)
    hovering over that lane now blocks it (before, the way out was not checked against it): with
    the column on its lanes it is refused, and one 3 m aside leaves its way as it was."""
    from planner.errors import SeparationError

    hold = next(p for p in digits.phases if p.name == "one")
    top = int(np.argmax(digits.trajectory.evaluate(hold.start_s)[:, 2]))
    others = np.array([k for k in range(digits.drones) if k != top])
    args = (digits.trajectory, top, hold.start_s + 0.2, others, digits.limits, digits.limits.top_speed_mps)
    first = plan_exit(*args)
    lane = first.trajectory.evaluate(first.trajectory.starts_s[1])[0] + [0.0, 0.0, 3.0]  # over where it turns down
    with pytest.raises(SeparationError, match="no clear way out"):
        plan_exit(*args, columns_m=lane[None])
    aside = plan_exit(*args, columns_m=lane[None] + [digits.limits.min_separation_m + 1.5, 0.0, 0.0])
    assert (
        aside.duration_s == pytest.approx(first.duration_s) and aside.min_distance_m >= digits.limits.min_separation_m
    )


@pytest.mark.parametrize("tau", [9.0, 25.0])
def test_a_drone_asked_to_leave_a_turning_wheel_flies_on_to_its_next_rest_and_leaves_apart(tau):
    """The wheel turns through its hold, so its drones are never at rest there (asking one to
    leave failed on an empty way out): it flies on to where its path next stands still, and its
    way out from there misses everyone by the separation (sampled every 10 ms)."""
    wheel = plan_show(load_spec(SHOWS / "wheel.toml"))
    others = np.arange(1, wheel.drones)
    out = plan_exit(wheel.trajectory, 0, tau, others, wheel.limits, wheel.limits.top_speed_mps)
    assert out.leave_tau_s >= tau
    for derivative in (1, 2):
        assert np.linalg.norm(wheel.trajectory.evaluate(out.leave_tau_s, derivative)[0]) < 1e-6
    if tau == 25.0:  # in the turning hold: not before the wheel stops
        hold = next(p for p in wheel.phases if p.name == "wheel")
        assert out.leave_tau_s >= hold.end_s - 1e-6
    assert _closest_on_the_way_out(wheel, out, others) >= wheel.limits.min_separation_m
    assert out.trajectory.evaluate(out.duration_s)[0, 2] == pytest.approx(0.0)


def test_the_way_down_keeps_clear_of_a_lost_drones_column_and_brings_nobody_nearer_to_it(digits):
    """The link to one drone is lost during the '1': the others come down without passing within
    the separation of the column from where it was last seen down to the ground. A spare waiting
    at the staging layer leaves room for that. A drone lost in the middle of the stroke has
    drones under it and above it: the optimal matching's straight ways down would cut through its
    column, so the ground spots are matched again; the drones above it swing clear of it, those
    under it leave it, and nobody comes nearer to it than where they stood (before, no way down
    was found and everyone hovered until the operator landed them in place)."""
    hold = next(p for p in digits.phases if p.name == "one")
    pos = digits.trajectory.evaluate(hold.start_s + 0.5)
    sep = digits.limits.min_separation_m
    margin = digits.limits.top_speed_mps * COLUMN_DT_S / 2  # the clearance's sampling bound

    def gaps(down, column):
        for t in np.arange(0.0, down.duration_s, 0.01):
            p = down.trajectory.evaluate(t)
            yield np.hypot(np.linalg.norm(p[:, :2] - column[:2], axis=1), np.maximum(p[:, 2] - column[2], 0.0))

    spare = int(np.flatnonzero(pos[:, 2] < 7.0)[-1])
    rest = np.array([k for k in range(digits.drones) if k != spare])
    down = plan_descent(pos[rest], digits.slots_m, digits.staging_lift_m, digits.limits, pos[spare][None])
    assert down.report.ok
    assert min(g.min() for g in gaps(down, pos[spare])) >= sep - 1e-9
    ends = down.trajectory.evaluate(down.duration_s)
    assert np.linalg.norm(ends[:, :2] - pos[spare][:2], axis=1).min() >= sep  # nobody lands under it
    # Lost while flying at 2 m/s, it may hover up to 2 m further on (fleet.held_drones.flown_on_m).
    wide = plan_descent(
        pos[rest], digits.slots_m, digits.staging_lift_m, digits.limits, pos[spare][None], None, None, [2.0]
    )
    start = next(gaps(wide, pos[spare]))
    assert (np.min(list(gaps(wide, pos[spare])), axis=0) >= np.minimum(sep + 2.0, start - margin) - 1e-9).all()
    ends = wide.trajectory.evaluate(wide.duration_s)
    assert np.linalg.norm(ends[:, :2] - pos[spare][:2], axis=1).min() >= sep + 2.0

    stroke = np.flatnonzero(pos[:, 2] > 7.0)
    middle = int(stroke[np.argsort(pos[stroke, 2])[len(stroke) // 2]])
    rest = np.array([k for k in range(digits.drones) if k != middle])
    column = pos[middle]
    start = next(gaps(plan_descent(pos[rest], digits.slots_m, digits.staging_lift_m, digits.limits), column))
    assert (start < sep).sum() >= 2 and (start > sep).sum() >= 2  # under it, and clear of it above and aside
    with pytest.raises(SeparationError, match="lost drone's column"):  # the optimal matching alone
        check = plan_descent(pos[rest], digits.slots_m, digits.staging_lift_m, digits.limits)
        if min(g[start >= sep].min() for g in gaps(check, column)) < sep:
            raise SeparationError("passes within the separation of the lost drone's column")
    down = plan_descent(pos[rest], digits.slots_m, digits.staging_lift_m, digits.limits, column[None])
    assert down.report.ok
    worst = np.min(list(gaps(down, column)), axis=0)
    assert (worst >= np.minimum(sep, start - margin) - 1e-9).all()
    ends = down.trajectory.evaluate(down.duration_s)
    assert np.linalg.norm(ends[:, :2] - column[:2], axis=1).min() >= sep


def _check_clear_of_a_lost_drone(show, pos, lost: int, reach_m: float) -> None:
    """Every other drone of ``pos`` comes down certified apart (sampled every 20 ms too), and
    keeps the separation from lost drone ``lost``'s column beyond its reach, or, if it stands
    nearer, comes no nearer than it stands."""
    sep, margin = show.limits.min_separation_m, show.limits.top_speed_mps * COLUMN_DT_S / 2
    rest = np.array([k for k in range(show.drones) if k != lost])
    column = pos[lost]
    down = plan_descent(pos[rest], show.slots_m, show.staging_lift_m, show.limits, column[None], None, None, [reach_m])
    assert down.report.ok
    times = np.arange(0.0, down.duration_s, 0.02)
    flown = np.stack([down.trajectory.evaluate(t) for t in times])
    assert min(pdist(p).min() for p in flown) >= sep - 1e-9
    apart = (
        np.hypot(np.linalg.norm(flown[..., :2] - column[:2], axis=2), np.maximum(flown[..., 2] - column[2], 0.0))
        - reach_m
    )
    assert (apart.min(axis=0) >= np.minimum(sep, apart[0] - margin) - 1e-9).all(), lost
    assert (np.linalg.norm(flown[-1, :, :2] - column[:2], axis=1) >= sep + reach_m).all()  # nobody lands under it


@pytest.mark.parametrize("reach_m", [0.0, 1.0])
def test_a_drone_lost_anywhere_in_the_digits_leaves_a_certified_way_down(digits, reach_m):
    """Whichever drone of the digits loses its link at the end of whichever formation, and
    however far on it may have flown (its reach), the others have a certified way down clear
    of its column (13 of these 96 had none: drones in its column, or its neighbours', whose every
    way to a ground spot passed nearer, and the show hovered on the plan until the operator
    landed it)."""
    for hold in (p for p in digits.phases if p.kind == "hold"):
        pos = digits.trajectory.evaluate(hold.end_s - 0.2)
        for lost in range(digits.drones):
            _check_clear_of_a_lost_drone(digits, pos, lost, reach_m)


@pytest.mark.parametrize("lost", [0, 8, 26, 36, 45])
def test_a_drone_lost_in_the_butterflys_wings_leaves_a_certified_way_down(butterfly, lost):
    """The fault campaign's butterfly held on the plan for good at its show's end with a lost
    drone in a wing ('the way down passes 0.74 m from a lost drone's column'): the ground spots
    matched again around its column had ways that crossed each other, and a drone beneath it
    at the wing's edge had every ground spot past the column. Now those drones are matched again
    and that one steps out of the column first. These five had no way down before."""
    pos = butterfly.trajectory.evaluate(next(p for p in butterfly.phases if p.kind == "hold").end_s - 0.2)
    _check_clear_of_a_lost_drone(butterfly, pos, lost, 0.0)


def test_a_drone_hovering_in_hold_atop_the_stroke_is_passed_by_the_separation_and_nobody_lands_under_it(digits):
    """The top of the '1' is held, heard and hovering in PX4's Hold: the drones below come down
    clear of where it hovers, the separation kept at every sample, leaving the ground under it
    free for its own landing."""
    hold = next(p for p in digits.phases if p.name == "one")
    pos = digits.trajectory.evaluate(hold.start_s + 0.5)
    sep = digits.limits.min_separation_m
    top = int(np.argmax(pos[:, 2]))
    rest = np.array([k for k in range(digits.drones) if k != top])
    down = plan_descent(pos[rest], digits.slots_m, digits.staging_lift_m, digits.limits, points_m=pos[top][None])
    assert down.report.ok
    for t in np.arange(0.0, down.duration_s, 0.01):
        assert np.linalg.norm(down.trajectory.evaluate(t) - pos[top], axis=1).min() >= sep - 1e-9, t
    ends = down.trajectory.evaluate(down.duration_s)
    assert np.linalg.norm(ends[:, :2] - pos[top][:2], axis=1).min() >= sep


def test_a_held_drone_nearer_than_its_clearance_is_never_come_nearer_on_the_way_down(digits):
    """A drone held in the middle of the '1' with its RTK lost must be kept 4 m from (its
    position is sure to a few metres only), but its neighbours in the stroke stand 3.2 m from it
    where the plan put them: the way down takes them no nearer than that, and everyone else keeps
    the 4 m (the fault campaign's butterfly hovered on the plan for good: 'passes 0.40 m from a
    held drone (to keep 3.22 m)')."""
    hold = next(p for p in digits.phases if p.name == "one")
    pos = digits.trajectory.evaluate(hold.start_s + 0.5)
    stroke = np.flatnonzero(pos[:, 2] > 7.0)
    middle = int(stroke[np.argsort(pos[stroke, 2])[len(stroke) // 2]])
    rest = np.array([k for k in range(digits.drones) if k != middle])
    apart, margin = 4.0, digits.limits.top_speed_mps * COLUMN_DT_S / 2
    start = np.linalg.norm(pos[rest] - pos[middle], axis=1)
    assert (start < apart).sum() >= 2
    down = plan_descent(
        pos[rest],
        digits.slots_m,
        digits.staging_lift_m,
        digits.limits,
        points_m=pos[middle][None],
        points_apart_m=apart,
    )
    assert down.report.ok
    worst = np.min(
        [
            np.linalg.norm(down.trajectory.evaluate(t) - pos[middle], axis=1)
            for t in np.arange(0.0, down.duration_s, 0.01)
        ],
        axis=0,
    )
    assert (worst >= np.minimum(apart, start - margin) - 1e-9).all()


def _fleet_on_a_driven_clock(show):
    """A Fleet with no links whose show clock a test sets: its legs and ways out, no MAVLink."""
    from types import SimpleNamespace

    from fleet.clock import ShowClock
    from fleet.show_runner import Fleet

    now = {"t": 0.0}
    fleet = Fleet(show, [])
    fleet.sessions = [SimpleNamespace(sysid=k + 1) for k in range(show.drones)]
    fleet.slot = {k: k for k in range(show.drones)}
    fleet.clock = ShowClock(t0=0.0, real=lambda: now["t"])
    return fleet, now


def _closest_flown(fleet, t_from: float, t_to: float, step_s: float = 0.01) -> tuple[float, float]:
    drones = list(fleet.slot)
    closest = (np.inf, 0.0)
    for t in np.arange(t_from, t_to, step_s):
        pos = fleet.planned_kinematics(drones, t)[0]
        airborne = pos[:, 2] > 0.3
        if airborne.sum() > 1:
            closest = min(closest, (float(pdist(pos[airborne]).min()), float(t)))
    return closest


@pytest.mark.parametrize("abort", [False, True])
def test_a_drone_on_its_way_out_stays_certified_through_a_pause_resume_or_abort(digits, abort):
    """Measured from the console: land 7 asked at 8.8 s, then a pause and an abort at 10.9 s; the
    way out ran on its own clock while everyone else stopped and came down: 0.91 m apart. The way
    out now runs on the show's warp, and the abort brings its drone down with everyone."""
    import asyncio

    fleet, now = _fleet_on_a_driven_clock(digits)

    async def scenario():
        now["t"] = 8.8
        assert await fleet.land_one(7)
        now["t"] = 10.9
        if abort:
            assert await fleet.abort_to_ground()
        else:
            assert await fleet.pause()
            now["t"] = 14.0
            assert await fleet.resume()

    asyncio.run(scenario())
    end = fleet.leg.start_s + fleet.leg.trajectory.duration_s + 2.0 if abort else 45.0
    closest, when = _closest_flown(fleet, 8.8, end)
    assert closest >= digits.limits.min_separation_m - 0.05, (closest, when, fleet.record.events)
    if abort:
        assert "abort: way down for 16 drones" in fleet.record.events[-1]  # drone 7 among them


def _held_brute_force(trajectory, top, tau, until, others, wait, land_mps, lag_s, dt=2e-3):
    """The closest any other drone comes, sampled every ``dt``, to a held drone hovering at ``top``
    for ``wait`` and then anywhere in the column from the ground up to where the slowest descent
    allowed would have it."""
    closest = np.inf
    for off in np.arange(0.0, until - tau + dt / 2, dt):
        them = trajectory.evaluate(min(tau + off, trajectory.duration_s))[others]
        if off < wait:
            d = np.linalg.norm(them - top, axis=1)
        else:
            highest = max(top[2] - land_mps * max(off - wait - lag_s, 0.0), 0.0)
            d = np.hypot(np.linalg.norm(them[:, :2] - top[:2], axis=1), np.maximum(them[:, 2] - highest, 0.0))
        closest = min(closest, float(d.min()))
    return closest


@settings(max_examples=8, deadline=None)
@given(st.floats(12.0, 33.0), st.integers(0, 15))
def test_a_drone_px4_is_landing_is_judged_on_its_column_from_now_as_sampling_finds(digits, tau, drone):
    """One PX4 lands itself (its battery failsafe) comes down from where it is: the bound on the
    others' distance to the column below it agrees with 500 Hz sampling, within the slack."""
    from planner.leaving import CHECK_DT_S, descent_clearance_m

    until, land, speed = 34.5, 0.7, digits.limits.top_speed_mps
    top = digits.trajectory.evaluate(tau)[drone]
    others = np.array([j for j in range(digits.drones) if j != drone])
    bound = descent_clearance_m(digits.trajectory, top, tau, until, others, speed, land)
    sampled = _held_brute_force(digits.trajectory, top, tau, until, others, 0.0, land, 0.0)
    assert bound <= sampled + 1e-9 and sampled - bound < speed * CHECK_DT_S + 1e-3


@settings(max_examples=8, deadline=None)
@given(st.sampled_from([13.0, 14.5, 20.0, 22.0, 30.0, 33.0]), st.integers(0, 15), st.floats(-0.4, 0.4))
def test_a_held_drone_comes_down_only_when_its_column_is_clear_as_sampling_finds(digits, tau, drone, dx):
    """A drone held off its plan (``dx`` beside its place) hovers until nobody's plan comes near
    the column below it as it descends: the bound agrees with 500 Hz sampling of every position
    the descent may take, and hovering longer is only chosen when coming down now is not clear."""
    from planner.leaving import CHECK_DT_S, plan_held_descent

    until, apart, land, lag = 34.5, 1.5, 0.7, 2.5
    top = digits.trajectory.evaluate(tau)[drone] + [dx, 0.0, 0.0]
    others = np.array([j for j in range(digits.drones) if j != drone])
    speed = digits.limits.top_speed_mps
    try:
        held = plan_held_descent(digits.trajectory, top, tau, until, others, speed, apart, land, lag)
    except SeparationError:
        # Refused only where hovering itself comes too close before any way down is clear (to
        # within the bound's slack: what a drone may close between its samples).
        slack = speed * CHECK_DT_S / 2
        assert _held_brute_force(digits.trajectory, top, tau, until, others, until, land, lag) < apart + slack + 1e-3
        return
    wait = until if held.wait_s is None else held.wait_s
    sampled = _held_brute_force(digits.trajectory, top, tau, until, others, wait, land, lag)
    assert held.clearance_m <= sampled + 1e-9
    if held.wait_s is not None:  # (hovering to the end, it may keep less from one that stood nearer)
        assert apart <= held.clearance_m
    if wait > 0:  # coming down at once was not clear
        assert _held_brute_force(digits.trajectory, top, tau, until, others, 0.0, land, lag, dt=0.01) < apart + 0.2


def test_a_drone_held_for_its_doubt_hovers_no_nearer_to_its_neighbours_than_they_stand(digits):
    """A drone in the middle of the '1' loses its RTK: it must be kept 4 m from, but its
    neighbours in the stroke stand 3.2 m from it where the plan has them. Hovering where it is to
    the end of the formation brings none nearer than that, so it hovers (before, this was
    refused: 'held 2.47 m from another drone's plan before its column is clear', and with no
    way out either the fault campaign's butterfly aborted). Once a neighbour's plan would come
    nearer than it stood, it is refused again."""
    from planner.leaving import CHECK_DT_S, plan_held_descent

    hold = next(p for p in digits.phases if p.name == "one")
    tau = hold.start_s + 0.5
    pos = digits.trajectory.evaluate(tau)
    stroke = np.flatnonzero(pos[:, 2] > 7.0)
    middle = int(stroke[np.argsort(pos[stroke, 2])[len(stroke) // 2]])
    others = np.array([j for j in range(digits.drones) if j != middle])
    now = np.linalg.norm(pos[others] - pos[middle], axis=1)
    apart, speed = 4.0, digits.limits.top_speed_mps
    assert (now < apart).sum() >= 2
    held = plan_held_descent(digits.trajectory, pos[middle], tau, hold.end_s, others, speed, apart, 0.7, 2.5)
    assert held.wait_s is None and held.clearance_m < apart  # it hovers to the end, as near as they stand
    slack = speed * CHECK_DT_S / 2
    for t in np.arange(tau, hold.end_s, 0.01):
        d = np.linalg.norm(digits.trajectory.evaluate(t)[others] - pos[middle], axis=1)
        assert (d >= np.minimum(apart, now - 2 * slack) - 1e-9).all(), t
    with pytest.raises(SeparationError, match="or no nearer than it is"):  # the next move brings them nearer
        plan_held_descent(digits.trajectory, pos[middle], tau, hold.end_s + 4.0, others, speed, apart, 0.7, 2.5)


def test_a_held_drone_waits_for_the_drone_below_it_to_move_away(digits):
    """Held in the second hold of the digits, slot 13's drone has a neighbour's path below it in
    the next transition: it hovers where it is until that has passed, then comes down; the
    same descent at once is not clear."""
    from planner.leaving import plan_held_descent

    tau, drone, apart, land, lag = 22.0, 12, 1.5, 0.7, 2.5
    top = digits.trajectory.evaluate(tau)[drone]
    others = np.array([j for j in range(digits.drones) if j != drone])
    speed = digits.limits.top_speed_mps
    held = plan_held_descent(digits.trajectory, top, tau, 34.5, others, speed, apart, land, lag)
    assert held.wait_s is not None and 2.0 < held.wait_s < 12.0
    assert _held_brute_force(digits.trajectory, top, tau, 34.5, others, 0.0, land, lag, dt=0.01) < apart
    assert _held_brute_force(digits.trajectory, top, tau, 34.5, others, held.wait_s, land, lag) >= apart


def test_a_spare_aloft_called_off_hovers_where_it_waits_clear_of_a_way_down(digits):
    """A spare waiting aloft is sent to a hole and called off before it sets off (the operator's
    veto): it is a spare aloft again, on the show's time. An abort then stops the show: the spare
    hovers where it waited (it does not come down at the plan's landing time while the others fly
    their way down), and the way down keeps clear of it."""
    import asyncio
    from dataclasses import replace
    from types import SimpleNamespace

    from fleet.clock import Leg
    from planner.ground import spare_spots
    from planner.insertion import plan_aloft
    from planner.show import TAKEOFF_SPEED_MPS

    fleet, now = _fleet_on_a_driven_clock(digits)
    limits = digits.limits
    climb = replace(limits, v_z_mps=min(limits.v_z_mps, TAKEOFF_SPEED_MPS))
    landing = float(digits.trajectory.starts_s[-2])
    spot = spare_spots(digits.slots_m, 1)[0]
    aloft = plan_aloft(digits.trajectory, spot, digits.staging_lift_m, landing, limits, climb, limits.top_speed_mps)
    spare = digits.drones
    rtk = SimpleNamespace(position_uncertainty_m=0.02)
    fleet.sessions.append(SimpleNamespace(sysid=spare + 1, spoolup_s=1.0, telemetry=rtk))
    fleet.spares, fleet.aloft = [spare], {spare: Leg(aloft.way.trajectory, kind="aloft")}
    fleet.slot.pop(4)  # slot 5's drone is gone (out of the show): a hole

    async def scenario():
        now["t"] = 20.0
        assert await fleet.send_spare(spare, 4, 20.0)
        assert fleet.slot[spare] == 4 and spare not in fleet.aloft
        now["t"] = 20.3  # before it sets off (1 s after it was chosen)
        fleet.call_off_spare(4)
        assert spare in fleet.aloft and spare not in fleet.slot
        now["t"] = 20.5
        assert await fleet.abort_to_ground()

    asyncio.run(scenario())
    assert any(e.endswith(f"spare {spare + 1} called off before it set off") for e in fleet.record.events)
    assert (
        "abort: way down for 15 drones" in fleet.record.events[-1]
        and "clear of 1 hovering ones" in fleet.record.events[-1]
    )
    end = fleet.leg.start_s + fleet.leg.trajectory.duration_s
    times = np.arange(20.5, max(end, landing) + 5.0, 0.5)
    where = np.stack([fleet.planned_kinematics([spare], t)[0][0] for t in times])
    assert np.allclose(where, aloft.hover_m, atol=1e-9)  # hovering where it waited, past the plan's landing
    down = fleet.leg.trajectory.sample(np.arange(0.0, fleet.leg.trajectory.duration_s, 0.05))
    assert np.linalg.norm(down - aloft.hover_m, axis=2).min() >= limits.min_separation_m - 0.05


def test_a_lost_drone_is_judged_on_hovering_to_the_return_not_on_a_descent_it_never_flies(digits):
    """Slot 1's drone at show time 20 s could come straight down at once if it were held, but lost
    it hovers (PX4's Hold) and is never told to land: someone's plan passes it at about half a
    metre before the return. The hover bound agrees with 500 Hz sampling."""
    from planner.leaving import hover_clearance_m, plan_held_descent

    tau, drone, until, speed = 20.0, 0, 34.5, digits.limits.top_speed_mps
    point = digits.trajectory.evaluate(tau)[drone]
    others = np.array([j for j in range(digits.drones) if j != drone])
    assert plan_held_descent(digits.trajectory, point, tau, until, others, speed, 1.5, 0.7, 2.5).wait_s == 0.0
    bound = hover_clearance_m(digits.trajectory, point, tau, until, others, speed)
    sampled = _held_brute_force(digits.trajectory, point, tau, until, others, until, 0.7, 2.5)
    assert bound <= sampled + 1e-9 and sampled - bound < 0.2
    assert bound < 1.0


@settings(max_examples=8, deadline=None)
@given(st.floats(21.0, 24.0), st.sampled_from([8, 14]), st.floats(-0.4, 0.4))
def test_a_held_drone_flies_out_keeping_its_doubt_from_everyone_or_no_nearer_than_it_was(digits, tau, drone, dx):
    """A drone held with its position in doubt (3.7 m to keep: its RTK lost) in the middle of the
    '2', where hovering it would come too near its neighbours, flies out back and down: at 100 Hz,
    every other drone's plan keeps that clearance from it, or (already nearer) comes no nearer
    than it was, to within the sampling's slack; it ends on the ground behind everyone."""
    from planner.leaving import CHECK_DT_S, HELD_EXIT_SPEED_MPS, plan_held_exit

    clearance, lag = 3.7, 1.5
    top = digits.trajectory.evaluate(tau)[drone] + [dx, 0.0, 0.0]
    others = np.array([j for j in range(digits.drones) if j != drone])
    speed = digits.limits.top_speed_mps
    try:
        out = plan_held_exit(digits.trajectory, top, tau, others, speed, clearance, digits.limits, lag)
    except SeparationError:
        return
    times = np.arange(0.0, out.duration_s, 0.01)
    me = out.trajectory.sample(times)[:, 0]
    them = digits.trajectory.sample(np.minimum(tau + times, digits.duration_s))[:, others]
    closest = np.linalg.norm(them - me[:, None], axis=2).min(axis=0)
    start = np.linalg.norm(digits.trajectory.evaluate(tau)[others] - top, axis=1)
    slack = (HELD_EXIT_SPEED_MPS * np.sqrt(2) + speed) * CHECK_DT_S / 2
    assert (closest >= np.minimum(clearance, start - 2 * slack) - 1e-9).all()
    assert abs(out.trajectory.evaluate(out.duration_s)[0][2]) < 1e-9
    assert out.trajectory.evaluate(out.duration_s)[0][1] > digits.slots_m[:, 1].max()
    assert np.allclose(out.trajectory.evaluate(lag)[0], top)  # it waits for OFFBOARD where it hovers


def _aloft_setting(show):
    """What a spare's way aloft is planned with, as the fleet plans it (``send_spares_aloft``):
    the climb's limits, the show's landing time, its fence and the in-flight fence's room, and
    the waiting spots behind the show."""
    from dataclasses import replace

    from planner.geofence import required_margin_m
    from planner.insertion import waiting_spots
    from planner.show import TAKEOFF_SPEED_MPS

    limits = show.limits
    climb = replace(limits, v_z_mps=min(limits.v_z_mps, TAKEOFF_SPEED_MPS))
    holds = [(p.start_s, p.end_s) for p in show.phases if p.kind == "hold"]
    room = required_margin_m(limits)
    spots = waiting_spots(show.trajectory, holds, limits.min_separation_m, show.staging_lift_m, show.geofence, room)
    return climb, float(show.trajectory.starts_s[-2]), show.geofence, room, spots


def test_spares_wait_aloft_behind_the_show_on_ways_of_their_own_clear_of_everyone(digits):
    """Two spares standing beside the grid take off with the show and wait behind it, at the
    formations' height, across its width (the first in the middle), each flying back beside the
    grid at a height of its own: at 100 Hz every slot's plan and the other spare stay beyond the
    separation, the waiting spots lie behind the rearmost point anyone flies and the ways keep
    the in-flight fence's room, and from there a spare reaches a hole in the '2' well within a
    hold's worth of time."""
    from planner.geofence import fence_clearance_m
    from planner.ground import spare_spots
    from planner.insertion import WAIT_APART, plan_aloft, plan_insertion

    limits, sep = digits.limits, digits.limits.min_separation_m
    climb, landing, fence, room, spots = _aloft_setting(digits)
    times = np.arange(0.0, digits.duration_s, 0.01)
    everyone = digits.trajectory.sample(times)
    assert (spots[:, 1] >= everyone[..., 1].max() + sep).all()
    assert (fence_clearance_m(spots, fence) >= room).all()
    assert abs(spots[0, 0] - np.median(everyone[..., 0])) < WAIT_APART * sep
    ways = []
    for rank, spot in enumerate(spare_spots(digits.slots_m, 2)[::-1]):  # the rearmost first
        args = (digits.trajectory, spot, digits.staging_lift_m, landing, limits, climb, limits.top_speed_mps)
        aloft = plan_aloft(*args, tuple(ways), spots[rank], WAIT_APART * sep * rank, fence, room)
        assert np.allclose(aloft.hover_m, spots[rank])
        ways.append(aloft.way)
    me = np.stack([w.at(times) for w in ways], axis=1)
    assert np.linalg.norm(everyone[:, :, None] - me[:, None], axis=3).min() >= sep
    assert np.linalg.norm(me[:, 0] - me[:, 1], axis=1).min() >= sep
    assert fence_clearance_m(me.reshape(-1, 3), fence).min() >= room
    hold = next(p for p in digits.phases if p.name == "two")
    others = np.array([j for j in range(digits.drones) if j != 6])
    ins = plan_insertion(
        digits.trajectory, 6, ways[0].at(np.array([hold.start_s]))[0], hold.start_s, others, limits,
        limits.top_speed_mps, digits.staging_lift_m, ways=(ways[1],), until_tau_s=digits.return_tau_s,
    )  # fmt: skip
    assert ins.join_tau_s - hold.start_s < 10.0


def test_every_butterfly_spare_waits_behind_it_going_round_a_wing_where_straight_back_crosses_it(butterfly):
    """Four spares beside the butterfly's grid: the later ones, climbing higher over the earlier
    ones' spots, would cross the wing's plane as it forms; they go round its end instead, so all
    four wait behind the show (none at the staging layer beside the grid, far from every hole),
    certified against everyone at 100 Hz and inside the fence's room."""
    from planner.errors import SeparationError
    from planner.geofence import fence_clearance_m
    from planner.ground import spare_spots
    from planner.insertion import WAIT_APART, plan_aloft, side_lanes_x

    show = butterfly
    limits, sep = show.limits, show.limits.min_separation_m
    climb, landing, fence, room, spots = _aloft_setting(show)
    sides = side_lanes_x(show.trajectory, sep)
    ways, round_the_end = [], 0
    for rank, spot in enumerate(spare_spots(show.slots_m, 4)[::-1]):  # the rearmost first
        args = (show.trajectory, spot, show.staging_lift_m, landing, limits, climb, limits.top_speed_mps, tuple(ways))
        side = min(sides, key=lambda x: abs(x - spot[0]))
        try:
            aloft = plan_aloft(*args, spots[rank], WAIT_APART * sep * rank, fence, room)
        except SeparationError:
            aloft = plan_aloft(*args, spots[rank], WAIT_APART * sep * rank, fence, room, side)
            round_the_end += 1
        assert np.allclose(aloft.hover_m, spots[rank])
        ways.append(aloft.way)
    assert round_the_end >= 1  # (straight back, the third crossed a wing 0.18 m from its plan)
    times = np.arange(0.0, show.duration_s, 0.01)
    everyone = show.trajectory.sample(times)
    me = np.stack([w.at(times) for w in ways], axis=1)
    assert np.linalg.norm(everyone[:, :, None] - me[:, None], axis=3).min() >= sep
    apart = np.linalg.norm(me[:, :, None] - me[:, None], axis=3) + np.eye(4) * 1e3
    assert apart.min() >= sep
    assert fence_clearance_m(me.reshape(-1, 3), fence).min() >= room


def test_a_hole_whose_drone_hovers_to_the_shows_end_is_taken_once_its_path_leaves_it(digits):
    """Slot 5's drone is held in the '2', 0.6 m behind its place; its column is never clear
    (the '3' forms below it), but nobody's plan comes nearer than the held clearance, so it
    hovers where it is until the show's end and lands after the others: a spare's way keeps
    the held clearance from where it hovers (a column would be kept clear only by the separation,
    and below a point that is not coming down). Its hole's path stays near it until the '3' forms
    apart from it; a spare waiting aloft is then sent, its way in and the hole's path keeping the
    held clearance from where it hovers at every 10 ms, and joins before the '3' holds."""
    import asyncio
    from types import SimpleNamespace

    from fleet.clock import Leg
    from planner.ground import spare_spots
    from planner.insertion import plan_aloft

    fleet, now = _fleet_on_a_driven_clock(digits)
    limits, sep = digits.limits, digits.limits.min_separation_m
    climb, landing, fence, room, spots = _aloft_setting(digits)
    spot = spare_spots(digits.slots_m, 1)[0]
    args = (digits.trajectory, spot, digits.staging_lift_m, landing, limits, climb, limits.top_speed_mps)
    aloft = plan_aloft(*args, (), spots[0], 0.0, fence, room)
    spare = digits.drones
    rtk = SimpleNamespace(position_uncertainty_m=0.02)
    fleet.sessions = [
        SimpleNamespace(sysid=k + 1, spoolup_s=1.0, telemetry=rtk, link_age_s=lambda: 0.0) for k in range(spare + 1)
    ]
    fleet.spares, fleet.aloft = [spare], {spare: Leg(aloft.way.trajectory, kind="aloft")}
    hold, top = next(p for p in digits.phases if p.name == "two"), 4
    where = digits.trajectory.evaluate(hold.start_s + 0.5)[top] + [0.0, 0.6, 0.0]  # where PX4's Hold stopped it
    fleet._left[top] = fleet.slot.pop(top)
    fleet.held[top] = where
    fleet._hovering.add(top)
    ways, columns = fleet.keepouts()
    assert not len(columns) and [w.label for w in ways] == ["held drone 5", "spare 17 aloft"]

    async def scenario():
        for t in np.arange(hold.start_s + 0.5, digits.return_tau_s, 1.0):
            now["t"] = float(t)
            if await fleet.send_spare(spare, top, float(t)):
                return float(t)
        return None

    sent = asyncio.run(scenario())
    assert sent is not None, [a.detail for a in fleet.record.alerts]
    apart = fleet.held_apart_m([top])
    times = np.arange(sent, digits.return_tau_s, 0.01)
    me = np.stack([fleet.planned_kinematics([spare], t)[0][0] for t in times])
    assert np.linalg.norm(me - where, axis=1).min() >= apart
    others = digits.trajectory.sample(times)[:, [j for j in range(digits.drones) if j != top]]
    assert np.linalg.norm(others - me[:, None], axis=2).min() >= sep
    three = next(p for p in digits.phases if p.name == "three")
    assert sent < three.start_s - 2.0 and fleet.ways[spare].trajectory.duration_s > 0  # joined before the '3' holds


def test_a_hole_refused_before_chooses_its_spare_after_the_others(digits):
    """Two holes side by side, one spare near both and one far: the optimal choice gives the near
    one to the hole it costs least. If that hole was refused before (its drone hovering in it, say:
    the butterfly's campaign spent the nearest spare there while the other hole got one 15 m
    away, joining 10 s later), the other hole chooses first and takes the near spare."""
    fleet, _ = _fleet_on_a_driven_clock(digits)
    tau = 21.5
    pos = digits.trajectory.evaluate(tau)
    a, b = 3, int(np.argsort(np.linalg.norm(pos - pos[3], axis=1))[1])  # neighbours
    near, far = (pos[a] + pos[b]) / 2 + [0.0, 6.0, 0.0], pos[a] + [30.0, 6.0, 0.0]
    spots = np.array([far, near])
    first = fleet._assign_spares([a, b], spots, tau, tau)
    chosen = next(j for j, rows in first.items() if rows[0] == 1)
    other = b if chosen == a else a
    fleet._told[chosen] = "no certified way in ..."
    order = fleet._assign_spares([a, b], spots, tau, tau)
    assert list(order) == [other, chosen] and order[other][0] == 1 and order[chosen][0] == 0


@pytest.mark.parametrize("how", ["held", "lost"])
def test_a_drone_out_of_control_one_neighbour_would_come_too_near_stays_and_that_neighbour_leaves(digits, how):
    """Slot 3's drone is held in the '2', 0.6 m behind its place (or its link is lost there, and
    it hovers near its last setpoint): hovering there, only slot 10's plan comes nearer than the
    held clearance (as the '3' forms, 9 s later), and its column is never clear. Before, the
    show aborted; now slot 10's drone leaves the show on its certified way out before that (its
    slot a hole for a spare), the drone out of control hovers to the show's end, and at every
    10 ms everyone still flying, the leaver on its way out included, keeps the held clearance
    from it (or no nearer than they stood)."""
    import asyncio
    from types import SimpleNamespace

    from fleet.frames import show_to_ned

    fleet, now = _fleet_on_a_driven_clock(digits)
    hold, out = next(p for p in digits.phases if p.name == "two"), 2
    t = hold.start_s + 0.5
    where = digits.trajectory.evaluate(t)[out] + ([0.0, 0.6, 0.0] if how == "held" else 0.0)
    ned = show_to_ned(where[None], digits.frame.heading_deg)[0]
    rtk = SimpleNamespace(position_uncertainty_m=0.02, vel_ned_mps=np.zeros(3), pos_ned_m=ned)
    fleet.sessions = [SimpleNamespace(sysid=k + 1, telemetry=rtk, link_age_s=lambda: 0.0) for k in range(digits.drones)]
    fleet.origin_show_m = {k: np.zeros(3) for k in range(digits.drones)}
    now["t"] = t
    if how == "held":
        fleet._left[out] = fleet.slot.pop(out)
        fleet.held[out] = where
        assert asyncio.run(fleet._bring_down_held(out, t))
        assert out in fleet._hovering
        said = "held off its plan; hovers where it is until the show's end, and lands after the others"
    else:
        fleet.lost[out + 1] = t - 0.3
        asyncio.run(fleet._keep_clear_of_lost(out, t, 0.3))
        said = "link lost, hovering near its last setpoint"
    assert fleet.leg.kind == "show", fleet.record.events
    assert list(fleet.ways) == [9] and fleet.ways[9].kind == "leave"
    assert f"drone 3: {said}; drones 10 leave the show to keep 1.58 m from it" in fleet.record.events[-1]
    apart, drones = fleet.held_apart_m([out]), sorted(k for k in fleet.slot if k != out)
    stood = np.linalg.norm(fleet.planned_kinematics(drones, t)[0] - where, axis=1)
    times = np.arange(t, digits.return_tau_s, 0.01)
    gaps = np.stack([np.linalg.norm(fleet.planned_kinematics(drones, s)[0] - where, axis=1) for s in times])
    assert (gaps >= np.minimum(apart, stood - 0.1)).all()
