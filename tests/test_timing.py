"""s(t) from Ruckig: from rest to rest, monotone, within its limits, and as short as they allow."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import InputError
from planner.limits import HEADROOM, Limits
from planner.timing import line_profile, unit_profile

positive = st.floats(min_value=0.05, max_value=20.0)


@settings(max_examples=60, deadline=None)
@given(positive, positive, positive)
def test_unit_profile_rest_to_rest_within_limits(v, a, j):
    p = unit_profile(v, a, j)
    t = np.linspace(0, p.duration_s, 4001)
    s = p.evaluate(t)
    assert np.isclose(s[0], 0, atol=1e-9) and np.isclose(s[-1], 1, atol=1e-9)
    assert np.all(np.diff(s) >= -1e-12)
    for k, limit in ((1, v), (2, a), (3, j)):
        assert np.abs(p.evaluate(t, k)).max() <= limit * (1 + 1e-6) + 1e-12
        assert p.max_abs(k) <= limit * (1 + 1e-6)
    assert abs(p.evaluate(0.0, 1)) < 1e-9 and abs(p.evaluate(p.duration_s, 1)) < 1e-9
    assert abs(p.evaluate(p.duration_s, 2)) < 1e-6
    # Continuity of s, s' and s'' across the pieces.
    for b in p.breaks_s[1:-1]:
        for k in (0, 1, 2):
            assert abs(p.evaluate(b - 1e-9, k) - p.evaluate(b + 1e-9, k)) < 1e-6 * max(1, j)


def test_profile_is_time_optimal_when_velocity_bound():
    # With huge acceleration and jerk the move takes almost exactly distance / speed.
    p = unit_profile(0.1, 1e4, 1e7)
    assert abs(p.duration_s - 10.0) < 0.01


def test_line_profile_is_set_by_the_most_constraining_drone():
    limits = Limits(v_xy_mps=4.0, v_z_mps=1.0, a_mps2=2.0, j_mps3=5.0)
    delta = np.array([[40.0, 0, 0], [0, 0, 5.0], [1.0, 1.0, 0]])
    p = line_profile(delta, limits)
    top = 1 - HEADROOM  # lines are timed just under the limits, for show files' rounding
    assert np.isclose(p.max_abs(1) * 40.0, 4.0 * top) or np.isclose(p.max_abs(1) * 5.0, 1.0 * top)
    assert p.max_abs(1) * 40.0 <= 4.0 * (1 + 1e-9) and p.max_abs(1) * 5.0 <= 1.0 * (1 + 1e-9)
    assert p.max_abs(2) * 40.0 <= 2.0 * (1 + 1e-9)


def test_bad_limits_are_refused():
    with pytest.raises(InputError, match="limits"):
        unit_profile(0.0, 1.0, 1.0)


def test_times_at_inverts_the_profile():
    p = unit_profile(0.3, 0.5, 2.0)
    t = np.linspace(0, p.duration_s, 50)
    s = p.evaluate(t)
    inner = (s > 1e-9) & (s < 1 - 1e-9)
    assert np.allclose(p.times_at(s[inner]), t[inner], atol=1e-6)


def test_a_line_nobody_moves_along_rests_at_its_start():
    """A way down planned while every drone already stands on its staging point has such a line;
    evaluating it crashed a GCS worker mid-abort."""
    rest = line_profile(np.zeros((3, 3)), Limits())
    assert rest.duration_s == 0.0
    for d in range(4):
        assert np.all(rest.evaluate(np.array([0.0, 1.0, 5.0]), d) == 0.0)
