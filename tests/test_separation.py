"""The separation certificate: exact in continuous time, never above the truth, finds what samples miss."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.limits import Limits
from planner.separation import certify, certify_stages
from planner.trajectory import HoldStage, Trajectory
from planner.transition import line

LIMITS = Limits()


def exact_all_pairs(start, delta):
    """Closest approach of every pair over s in [0, 1], no culling (N^2, for small N only)."""
    i, j = np.triu_indices(len(start), 1)
    da, dd = start[i] - start[j], delta[i] - delta[j]
    dd2 = (dd**2).sum(1)
    s = np.clip(np.where(dd2 > 0, -(da * dd).sum(1) / np.where(dd2 > 0, dd2, 1), 0), 0, 1)
    d = np.linalg.norm(da + s[:, None] * dd, axis=1)
    k = np.argmin(d)
    return d[k], (i[k], j[k]), s[k]


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 30), st.integers(0, 100_000), st.floats(0.5, 60.0))
def test_certificate_is_exact_and_never_above_dense_sampling(n, seed, spread):
    rng = np.random.default_rng(seed)
    start = rng.uniform(0, spread, (n, 3))
    end = rng.uniform(0, spread, (n, 3)) + rng.uniform(-20, 20, 3)
    stage = line("t", start, end, LIMITS)
    report = certify_stages([stage], threshold_m=1.5)
    truth, pair, s_true = exact_all_pairs(start, end - start)
    assert np.isclose(report.min_distance_m, truth, rtol=1e-9, atol=1e-9)
    # Dense sampling in time can only see distances at or above the continuous minimum.
    times = np.linspace(0, stage.duration_s, 2001)
    s = stage.profile.evaluate(times)
    pos = start[None] + s[:, None, None] * (end - start)[None]
    i, j = np.triu_indices(n, 1)
    sampled = np.linalg.norm(pos[:, i] - pos[:, j], axis=2).min()
    assert report.min_distance_m <= sampled + 1e-9
    # The reported time is when that pair is that close.
    a, b = report.pair
    at = stage.evaluate(report.time_s)
    assert np.isclose(np.linalg.norm(at[a] - at[b]), report.min_distance_m, atol=1e-6)


def test_planted_near_miss_between_samples_is_found():
    """Two drones cross 0.3 m apart for an instant that 1 Hz (or even 10 Hz) samples step over."""
    rng = np.random.default_rng(1)
    others = rng.uniform(0, 30, (40, 3)) * [1, 1, 0] + [0, 0, 80] + np.arange(40)[:, None] * [0, 0, 2]
    a0, a1 = np.array([-20.0, 50.0, 20.0]), np.array([20.0, 50.0, 20.0])
    b0, b1 = np.array([0.0, 30.0, 20.3]), np.array([0.0, 70.0, 20.3])
    start = np.vstack([others, a0, b0])
    end = np.vstack([others + [5, 0, 0], a1, b1])
    stage = line("t", start, end, Limits(v_xy_mps=12.0, a_mps2=8.0, j_mps3=40.0))
    report = certify_stages([stage], 1.5)
    assert report.pair == (40, 41)
    assert np.isclose(report.min_distance_m, 0.3, atol=1e-9)
    assert len(report.violations) == 1 and not report.ok
    coarse = np.arange(0, stage.duration_s, 0.1)
    seen = min(np.linalg.norm(stage.evaluate(t)[40] - stage.evaluate(t)[41]) for t in coarse)
    assert seen > 0.3 + 0.1  # sampling misses how close it gets


def test_hold_stage_minimum_is_the_spacing():
    pos = np.array([[0, 0, 20], [1.7, 0, 20], [5, 0, 20]], float)
    report = certify(Trajectory((HoldStage("h", pos, 2.0),)), 1.5)
    assert np.isclose(report.min_distance_m, 1.7) and report.pair == (0, 1) and report.ok


def test_far_apart_drones_report_their_true_minimum():
    pos = np.array([[0, 0, 20], [40, 0, 20]], float)
    report = certify(Trajectory((HoldStage("h", pos, 1.0),)), 1.5)
    assert np.isclose(report.min_distance_m, 40.0)


def test_downwash_ellipsoid_flags_drones_stacked_vertically():
    stacked = np.array([[0, 0, 20], [0, 0, 22]], float)
    traj = Trajectory((HoldStage("h", stacked, 1.0),))
    assert certify(traj, 1.5).ok
    report = certify(traj, 1.5, downwash_ratio=2.0)
    assert not report.ok and np.isclose(report.min_distance_m, 1.0)
    side_by_side = Trajectory((HoldStage("h", np.array([[0, 0, 20], [2, 0, 20]], float), 1.0),))
    assert certify(side_by_side, 1.5, downwash_ratio=2.0).ok


def random_poly_stage(rng, n, k):
    from planner.trajectory import PolyStage

    breaks = np.concatenate([np.zeros((n, 1)), np.cumsum(rng.uniform(0.5, 3.0, (n, k)), axis=1)], axis=1)
    breaks[:, -1] = breaks[:, -1].max()  # all drones end together
    coeffs = np.zeros((n, k, 4, 3))
    pos = rng.uniform(0, 15, (n, 3))
    for m in range(k):  # continuous position, random smooth pieces
        coeffs[:, m, 0] = pos
        coeffs[:, m, 1:] = rng.normal(0, [[1.0], [0.3], [0.05]], (n, 3, 3))
        dur = (breaks[:, m + 1] - breaks[:, m])[:, None]
        pos = pos + sum(coeffs[:, m, q] * dur**q for q in (1, 2, 3))
    return PolyStage("p", breaks, coeffs)


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 12), st.integers(1, 4), st.integers(0, 10_000))
def test_polynomial_certificate_is_a_lower_bound_close_to_the_truth(n, k, seed):
    from planner.separation import certify_stage

    stage = random_poly_stage(np.random.default_rng(seed), n, k)
    report = certify_stage(stage, 1.5)
    times = np.linspace(0, stage.duration_s, 6001)
    pos = stage.at(np.repeat(np.arange(n), len(times)), np.tile(times, n)).reshape(n, len(times), 3).transpose(1, 0, 2)
    i, j = np.triu_indices(n, 1)
    sampled = np.linalg.norm(pos[:, i] - pos[:, j], axis=2).min()
    assert report.min_distance_m <= sampled + 1e-9
    if sampled < 2.0:  # within the culling radius the bound is tight
        assert sampled - report.min_distance_m < 0.05


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 6), st.integers(1, 4), st.integers(0, 10_000))
def test_polynomial_limits_are_exact_extrema(n, k, seed):
    from planner.kinematics import poly_maxima

    stage = random_poly_stage(np.random.default_rng(seed), n, k)
    vxy, vz, acc, jerk = poly_maxima(stage)
    times = np.linspace(0, stage.duration_s, 20001)
    drones, at = np.repeat(np.arange(n), len(times)), np.tile(times, n)
    v = stage.at(drones, at, 1).reshape(n, len(times), 3).transpose(1, 0, 2)
    a = stage.at(drones, at, 2).reshape(n, len(times), 3).transpose(1, 0, 2)
    assert np.all(vxy >= np.linalg.norm(v[..., :2], axis=2).max(axis=0) - 1e-9)
    assert np.allclose(vxy, np.linalg.norm(v[..., :2], axis=2).max(axis=0), rtol=1e-3)
    assert np.allclose(vz, np.abs(v[..., 2]).max(axis=0), rtol=1e-3)
    assert np.allclose(acc, np.linalg.norm(a, axis=2).max(axis=0), rtol=1e-3)
