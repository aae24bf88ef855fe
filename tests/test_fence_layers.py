"""The geofence layers' geometry and decisions, without flying: clearances, stopping points,
bubbles with their grace, predictive trips."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.bubbles import Bubbles, bubble_radius_m
from fleet.predictive_fence import PredictiveFence
from planner.geofence import Geofence, fence_clearance_m, stopping_points

BOX = Geofence((np.array([[-10.0, -5.0], [10.0, -5.0], [10.0, 5.0], [-10.0, 5.0]]),), (True,), 30.0)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-15, 15), y=st.floats(-8, 8), z=st.floats(0, 40))
def test_clearance_in_a_box_is_the_distance_to_its_nearest_wall_or_ceiling(x, y, z):
    got = fence_clearance_m(np.array([[x, y, z]]), BOX)[0]
    inside = abs(x) <= 10 and abs(y) <= 5
    if inside:
        want = min(10 - abs(x), 5 - abs(y), 30 - z)
    else:
        outside = np.hypot(max(abs(x) - 10, 0), max(abs(y) - 5, 0))
        want = min(-outside, 30 - z)
    assert abs(got - want) < 1e-9


def test_an_exclusion_polygon_counts_from_its_edge():
    hole = Geofence(
        BOX.polygons + (np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]),), (True, False), 30.0
    )
    got = fence_clearance_m(np.array([[0.0, 0.0, 1.0], [3.0, 0.0, 1.0]]), hole)
    assert np.allclose(got, [-1.0, 2.0])


def test_stopping_points_lie_ahead_by_latency_and_braking():
    pos, vel = np.zeros((1, 3)), np.array([[4.0, 0.0, 0.0]])
    assert np.allclose(stopping_points(pos, vel, 2.0, latency_s=0.5), [[4.0 * 0.5 + 16 / 4, 0, 0]])


def test_two_drones_inside_their_bubbles_keep_the_hard_clearance():
    r = bubble_radius_m(1.83, clearance_m=0.8)
    assert abs(1.83 - 2 * r - 0.8) < 1e-12 and bubble_radius_m(0.5) == 0.0


def test_a_bubble_trips_only_after_its_grace_and_re_entering_in_time_cancels():
    b = Bubbles(radius_m=0.5, grace_s=0.5)  # (the default grace is shorter)
    assert b.check(10.0, {1: 0.7, 2: 0.2}) == []
    assert b.check(10.3, {1: 0.3}) == []  # back inside in time: the clock starts again
    assert b.check(10.6, {1: 0.8}) == [] and b.check(11.0, {1: 0.8}) == []
    assert b.check(11.2, {1: 0.9}) == [1] and b.check(11.5, {1: 1.0}) == []  # once


def test_after_a_stall_of_the_gcs_no_drone_is_judged_until_the_excuse_ends():
    b = Bubbles(radius_m=0.5, grace_s=0.3)
    assert b.check(10.0, {1: 0.9}) == []
    b.excuse(until_s=12.0)  # the stream stalled: everyone fell behind setpoints they never got
    assert b.check(10.5, {1: 1.5, 2: 1.2}) == [] and b.check(11.9, {1: 0.9, 2: 0.4}) == []
    assert b.check(12.0, {1: 0.9}) == [] and b.check(12.3, {1: 0.9}) == [1]  # its grace counts from the end


def test_a_predicted_breach_trips_before_the_drone_reaches_the_fence():
    watch = PredictiveFence(BOX, decel_mps2=3.0)
    pos = np.array([[6.0, 0.0, 10.0], [6.0, 0.0, 10.0]])
    vel = np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # 4 m from the wall: one heading for it at 3 m/s
    tripped = watch.check([1, 2], pos, vel)
    assert [s for s, _ in tripped] == [1] and tripped[0][1] < 2.0 and watch.check([1, 2], pos, vel) == []
    assert not watch.aborts(1, 16) and watch.aborts(2, 16) and not watch.aborts(2, 200) and watch.aborts(3, 200)
