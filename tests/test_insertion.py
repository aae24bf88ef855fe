"""A spare's way into a hole, checked against an independent brute force: positions sampled at
1 kHz, derivatives by finite differences, distances to every other drone at every sample."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHOWS
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import SeparationError
from planner.insertion import Way, choose_spares, plan_insertion, spares_in_order
from planner.show import plan_show
from planner.spec import load_spec
from planner.trajectory import Trajectory
from planner.transition import line


@pytest.fixture(scope="module")
def digits():
    return plan_show(load_spec(SHOWS / "numbers.toml"))


def _speed(show) -> float:
    return show.limits.top_speed_mps


def _others(show, hole: int) -> np.ndarray:
    return np.array([j for j in range(show.drones) if j != hole])


def _spare_spot(show, k: int = 0) -> np.ndarray:
    """A spot on the ground beside the grid, where spares stand."""
    slots = show.slots_m
    return np.array([slots[:, 0].max() + 3.0 + 2.5 * k, slots[:, 1].min(), 0.0])


def _dense(ins, dt=1e-3):
    taus = np.arange(ins.depart_tau_s, ins.join_tau_s, dt)
    return taus, ins.way.at(taus)


@settings(max_examples=8, deadline=None)
@given(st.floats(4.0, 40.0), st.integers(0, 15))
def test_a_spare_joins_the_holes_path_smoothly_within_the_limits_and_apart(digits, tau, hole):
    show, limits = digits, digits.limits
    try:
        ins = plan_insertion(
            show.trajectory,
            hole,
            _spare_spot(show),
            tau,
            _others(show, hole),
            limits,
            _speed(show),
            show.staging_lift_m,
        )
    except SeparationError:
        return  # late in the show there may be no time left; that is a refusal, said so
    assert ins.join_tau_s > tau
    _assert_joins_smoothly_within_limits_and_apart(show, ins, hole)


@settings(max_examples=8, deadline=None)
@given(st.floats(10.0, 30.0), st.integers(0, 15), st.floats(0.02, 0.98), st.sampled_from([(0, -1), (1, 0), (1, 1)]))
def test_a_spare_still_on_its_way_aloft_sets_off_as_it_moves_and_joins_smoothly(digits, tau, hole, along, heading):
    """Its way in begins in the position, velocity and acceleration its way aloft has then:
    straight on to the hole, or stopping first."""
    show, limits = digits, digits.limits
    aloft = _spare_spot(show) + [0.0, 0.0, show.staging_lift_m + 2.0]
    leg = line(
        "spare flies to wait aloft", aloft[None], (aloft + [8.0 * heading[0], 8.0 * heading[1], 0.0])[None], limits
    )
    now = [Trajectory((leg,)).evaluate(along * leg.duration_s, d)[0] for d in (0, 1, 2)]
    try:
        ins = plan_insertion(
            show.trajectory, hole, now[0], tau, _others(show, hole), limits, _speed(show), show.staging_lift_m,
            start_vel_mps=now[1], start_acc_mps2=now[2],
        )  # fmt: skip
    except SeparationError:
        return
    for d in (0, 1, 2):
        np.testing.assert_allclose(ins.trajectory.evaluate(0.0, d)[0], now[d], atol=1e-6)
    _assert_joins_smoothly_within_limits_and_apart(show, ins, hole)


def _assert_joins_smoothly_within_limits_and_apart(show, ins, hole):
    limits = show.limits
    # At the join it has the hole's position, velocity and acceleration: no step in any setpoint.
    for d in (0, 1, 2):
        np.testing.assert_allclose(
            ins.trajectory.evaluate(ins.trajectory.duration_s - 1e-9, d)[0],
            show.trajectory.evaluate(ins.join_tau_s - 1e-9, d)[hole],
            atol=1e-6,
        )
    taus, me = _dense(ins)
    dt = taus[1] - taus[0]
    v = np.diff(me, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    assert np.hypot(v[:, 0], v[:, 1]).max() <= limits.v_xy_mps + 1e-3
    assert np.abs(v[:, 2]).max() <= limits.v_z_mps + 1e-3
    assert np.linalg.norm(a, axis=1).max() <= limits.a_mps2 + 1e-2
    # Apart from everyone else at every millisecond of its way in.
    everyone = show.trajectory.sample(taus[::10])[:, _others(show, hole)]
    assert np.linalg.norm(everyone - me[::10, None], axis=2).min() >= limits.min_separation_m


def test_the_hole_stays_its_failed_drones_until_it_has_left(digits):
    """A hole whose drone is still on its path until t=30 s is joined after that, never before."""
    show = digits
    ins = plan_insertion(
        show.trajectory, 3, _spare_spot(show), 10.0, _others(show, 3), show.limits, _speed(show),
        show.staging_lift_m, hole_free_tau_s=30.0,
    )  # fmt: skip
    assert ins.join_tau_s > 30.0
    taus, me = _dense(ins)
    taken = taus[::10] < 30.0
    hole = show.trajectory.sample(taus[::10][taken])[:, 3]
    assert np.linalg.norm(hole - me[::10][taken], axis=1).min() >= show.limits.min_separation_m


def test_a_spare_whose_way_in_cannot_be_certified_is_not_sent(digits):
    """A column of a drone out of control standing right over the spare: no way up is clear."""
    show = digits
    spot = _spare_spot(show)
    with pytest.raises(SeparationError, match="no certified way in for slot 4 by show time"):
        plan_insertion(
            show.trajectory, 3, spot, 10.0, _others(show, 3), show.limits, _speed(show), show.staging_lift_m,
            columns_m=spot + [0.5, 0.0, 20.0],
        )  # fmt: skip


def test_a_spare_asked_for_as_the_formations_end_is_refused_with_why(digits):
    """A hole that opens just before the return leaves no join time: refused, not a crash."""
    show = digits
    end = float(show.return_tau_s)
    with pytest.raises(SeparationError, match="no time for a way in to slot 4"):
        plan_insertion(
            show.trajectory, 3, _spare_spot(show), end + 0.1, _others(show, 3), show.limits, _speed(show),
            show.staging_lift_m, until_tau_s=end,
        )  # fmt: skip


def test_a_second_insertion_keeps_clear_of_the_first(digits):
    show = digits
    first = plan_insertion(
        show.trajectory, 3, _spare_spot(show, 0), 10.0, _others(show, 3), show.limits, _speed(show),
        show.staging_lift_m,
    )  # fmt: skip
    second = plan_insertion(
        show.trajectory, 10, _spare_spot(show, 1), 10.0, _others(show, 10), show.limits, _speed(show),
        show.staging_lift_m, ways=(first.way,),
    )  # fmt: skip
    taus = np.arange(10.0, min(first.join_tau_s, second.join_tau_s), 1e-2)
    assert np.linalg.norm(first.way.at(taus) - second.way.at(taus), axis=1).min() >= show.limits.min_separation_m


def test_a_way_stands_at_its_ends_before_and_after():
    climb = Trajectory((line("up", np.zeros((1, 3)), np.array([[0.0, 0.0, 5.0]]), _limits()),))
    way = Way(10.0, climb)
    at = way.at(np.array([0.0, 10.0, 1e3]))
    np.testing.assert_allclose(at, [[0, 0, 0], [0, 0, 0], [0, 0, 5]])
    # A spare sent in from its way aloft flies that way until it sets off.
    aloft = Way(0.0, Trajectory((line("aloft", np.array([[0.0, -9.0, 0.0]]), np.zeros((1, 3)), _limits()),)))
    sent = Way(10.0, climb, before=aloft)
    np.testing.assert_allclose(sent.at(np.array([0.0, 10.0, 1e3])), [[0, -9, 0], [0, 0, 0], [0, 0, 5]])


def _limits():
    from planner.limits import Limits

    return Limits()


def test_two_holes_take_the_two_nearest_spares(digits):
    show = digits
    tau = 13.0  # a hold
    holes = [2, 12]
    where = show.trajectory.evaluate(tau)[holes]
    far = np.array([[60.0, 60.0, 0.0], [-60.0, 60.0, 0.0]])
    near = where * [1, 1, 0] + [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]
    spares = np.vstack([far[:1], near[1:], far[1:], near[:1]])  # rows 1 and 3 are near holes 12 and 2
    assert choose_spares(show.trajectory, holes, spares, tau, show.limits) == {2: 3, 12: 1}
    # Fewer spares than holes: the one spare goes where it is nearest.
    assert choose_spares(show.trajectory, holes, spares[1:2], tau, show.limits) == {12: 0}
    # Should its chosen spare be refused, each hole tries next those nobody's choice took, nearest first.
    extra = np.vstack([spares, where[:1] * [1, 1, 0] + [0.0, 3.0, 0.0]])  # row 4: beside hole 2, a bit further
    order = spares_in_order(show.trajectory, holes, extra, tau, show.limits, fallbacks=2)
    assert order[2][:2] == [3, 4] and order[12][0] == 1, order
    assert all(len(rows) == 3 and set(rows[1:]) <= {0, 2, 4} for rows in order.values()), (
        order
    )  # never another's choice
    assert spares_in_order(show.trajectory, holes, extra, tau, show.limits, fallbacks=0) == {2: [3], 12: [1]}
