"""Paths through waypoints: through every waypoint, at rest at the ends, smooth, within all limits."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.limits import Limits
from planner.waypoints import min_snap, plan_path

point = st.tuples(*[st.floats(-30, 30)] * 2, st.floats(10, 40))


@settings(max_examples=25, deadline=None)
@given(st.lists(point, min_size=2, max_size=6, unique=True))
def test_path_passes_waypoints_rests_at_ends_and_meets_limits(points):
    wp = np.array(points)
    if np.min(np.linalg.norm(np.diff(wp, axis=0), axis=1)) < 0.5:
        return
    limits = Limits(v_xy_mps=4.0, v_z_mps=2.0, a_mps2=2.5, j_mps3=5.0)
    path = plan_path(wp, limits)
    assert np.allclose(path.evaluate(path.breaks_s), wp, atol=1e-4)
    for d in (1, 2, 3):
        assert np.abs(path.evaluate([0.0, path.duration_s], d)).max() < 1e-5
    t = np.linspace(0, path.duration_s, 8001)
    v, a, j = (path.evaluate(t, d) for d in (1, 2, 3))
    slack = 1 + 1e-6
    assert np.linalg.norm(v[:, :2], axis=1).max() <= limits.v_xy_mps * slack
    assert np.abs(v[:, 2]).max() <= limits.v_z_mps * slack
    assert np.linalg.norm(a, axis=1).max() <= limits.a_mps2 * slack
    assert np.linalg.norm(j, axis=1).max() <= limits.j_mps3 * slack
    # The reported maxima are exact: dense samples reach them.
    m = path.maxima()
    assert abs(m["v_xy"] - np.linalg.norm(v[:, :2], axis=1).max()) < 1e-3 * max(1, m["v_xy"])


def test_min_snap_is_continuous_to_the_sixth_derivative_at_waypoints():
    wp = np.array([[0, 0, 20], [8, 2, 24], [12, 9, 20], [3, 12, 26.0]])
    path = min_snap(wp, np.array([3.0, 4.0, 2.5]))
    for b in path.breaks_s[1:-1]:
        for d in range(0, 7):
            left, right = path.evaluate(b - 1e-9, d), path.evaluate(b + 1e-9, d)
            assert np.abs(left - right).max() < 1e-3 * (1 + np.abs(left).max())
