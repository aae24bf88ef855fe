"""Paths through waypoints (moving formations, detours): minimum-snap polynomials, timed with
TOPPRA, jerk bounded by time scaling and verified on the polynomials.

1. TOPPRA times the geometric path through the waypoints to the velocity and acceleration limits
   (per-axis boxes inside the norm limits); the times it gives each waypoint allocate the segments.
2. The minimum-snap polynomial (the paper's J) is solved through the waypoints with those segment
   durations: with free interior derivatives the optimum is the degree-7 spline continuous
   through the 6th derivative, at rest (velocity, acceleration, jerk zero) at both ends.
3. TOPPRA knows no jerk limit, and the smooth polynomial differs from TOPPRA's profile, so the
   polynomial is stretched uniformly in time (velocity scales by 1/k, acceleration by 1/k^2, jerk
   by 1/k^3) until its exact maxima, from the roots of its derivatives, meet every limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.errors import InputError
from planner.limits import Limits

DEGREE = 7


@dataclass(frozen=True)
class SnapPath:
    """Piecewise degree-7 polynomial in time: ``breaks_s`` (K+1,), ``coeffs`` (K, 8, 3) ascending."""

    breaks_s: np.ndarray
    coeffs: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.breaks_s[-1])

    def evaluate(self, t_s, derivative: int = 0) -> np.ndarray:
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.duration_s)
        k = np.clip(np.searchsorted(self.breaks_s, t, side="right") - 1, 0, len(self.coeffs) - 1)
        tau = t - self.breaks_s[k]
        c = self.derivative(derivative)[k]
        powers = tau[:, None] ** np.arange(c.shape[1])[None, :]
        return np.einsum("tp,tpd->td", powers, c)

    def derivative(self, n: int) -> np.ndarray:
        """The coefficients (K, 8 - n, 3), ascending, of the path's n-th derivative."""
        c = self.coeffs
        for _ in range(n):
            c = c[:, 1:] * np.arange(1, c.shape[1])[None, :, None]
        return c

    def stretched(self, k: float) -> SnapPath:
        """The same path k times slower: velocity / k, acceleration / k^2, jerk / k^3."""
        return SnapPath(self.breaks_s * k, self.coeffs / k ** np.arange(self.coeffs.shape[1])[None, :, None])

    def maxima(self) -> dict[str, float]:
        """Exact maxima of horizontal and vertical speed, |acceleration| and |jerk|."""
        out = {"v_xy": 0.0, "v_z": 0.0, "a": 0.0, "j": 0.0}
        derivs = [self.derivative(n) for n in range(1, 5)]
        for k in range(len(self.coeffs)):
            dur = self.breaks_s[k + 1] - self.breaks_s[k]
            v, a, j, s = (d[k] for d in derivs)
            for name, poly, axes, rate in (
                ("v_xy", v, [0, 1], a),
                ("v_z", v, [2], a),
                ("a", a, [0, 1, 2], j),
                ("j", j, [0, 1, 2], s),
            ):
                # Critical points of |p(t)|^2 are roots of p . p' (a polynomial in t).
                prod = sum(np.polymul(poly[::-1, d], rate[::-1, d]) for d in axes)
                roots = np.roots(np.trim_zeros(np.atleast_1d(prod), "f")) if np.any(prod) else np.array([])
                taus = np.concatenate(
                    [[0.0, dur], roots.real[(np.abs(roots.imag) < 1e-9) & (roots.real >= 0) & (roots.real <= dur)]]
                )
                vals = np.stack([np.polyval(poly[::-1, d], taus) for d in axes], axis=1)
                out[name] = max(out[name], float(np.linalg.norm(vals, axis=1).max()))
        return out


def _row(t: float, derivative: int) -> np.ndarray:
    n = DEGREE + 1
    out = np.zeros(n)
    for p in range(derivative, n):
        out[p] = np.prod(np.arange(p - derivative + 1, p + 1)) * t ** (p - derivative)
    return out


def min_snap(waypoints_m: np.ndarray, durations_s: np.ndarray) -> SnapPath:
    """The minimum-snap path through the waypoints (W, D) with given segment durations, at rest
    at both ends: coefficients (K, 8, D). D is 3 for one path; a formation's drones, timed alike,
    solve as one system with 3 columns each (the optimum is linear in the waypoints)."""
    unit = float(np.mean(durations_s))  # solve in time units near 1: powers up to t^7 stay well conditioned
    path = _min_snap_unit(np.asarray(waypoints_m, dtype=float), np.asarray(durations_s, dtype=float) / unit)
    return SnapPath(path.breaks_s * unit, path.coeffs / unit ** np.arange(DEGREE + 1)[None, :, None])


def _min_snap_unit(waypoints_m: np.ndarray, durations_s: np.ndarray) -> SnapPath:
    wp = waypoints_m
    K, n = len(wp) - 1, DEGREE + 1
    rows, rhs = [], []
    for k, T in enumerate(durations_s):
        base = k * n
        for where, point in ((0.0, wp[k]), (T, wp[k + 1])):
            r = np.zeros(K * n)
            r[base : base + n] = _row(where, 0)
            rows.append(r), rhs.append(point)
        if k + 1 < K:  # continuity of derivatives 1..6 into the next segment
            for d in range(1, 7):
                r = np.zeros(K * n)
                r[base : base + n] = _row(T, d)
                r[base + n : base + 2 * n] = -_row(0.0, d)
                rows.append(r), rhs.append(np.zeros(wp.shape[1]))
    for d in (1, 2, 3):  # at rest at both ends
        for seg, where in ((0, 0.0), (K - 1, durations_s[-1])):
            r = np.zeros(K * n)
            r[seg * n : (seg + 1) * n] = _row(where, d)
            rows.append(r), rhs.append(np.zeros(wp.shape[1]))
    # 2K waypoint + 6(K-1) continuity + 6 rest conditions fix all 8K coefficients: the minimum-snap
    # optimum is exactly the degree-7 spline continuous through the 6th derivative.
    sol = np.linalg.solve(np.array(rows), np.array(rhs))
    return SnapPath(np.concatenate([[0.0], np.cumsum(durations_s)]), sol.reshape(K, n, wp.shape[1]))


def _toppra_durations(wp: np.ndarray, limits: Limits) -> np.ndarray:
    import toppra as ta  # here: it loads matplotlib and scipy.interpolate (about a second), and most shows never move

    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))])
    s /= s[-1]
    path = ta.SplineInterpolator(s, wp)
    vlim = np.array([limits.v_xy_mps / np.sqrt(2)] * 2 + [limits.v_z_mps])
    alim = np.full(3, limits.a_mps2 / np.sqrt(3))
    solver = ta.algorithm.TOPPRA(
        [
            ta.constraint.JointVelocityConstraint(np.column_stack([-vlim, vlim])),
            ta.constraint.JointAccelerationConstraint(np.column_stack([-alim, alim])),
        ],
        path,
        gridpoints=np.linspace(0, 1, 101),
        parametrizer="ParametrizeConstAccel",
    )
    traj = solver.compute_trajectory(0, 0)
    if traj is None:
        raise InputError("TOPPRA found no timing for the waypoints; check the limits")
    t = np.linspace(0, traj.duration, 2001)
    pos = traj(t)
    # When the timed path passes each waypoint: the sample nearest to it.
    times = np.array([t[np.argmin(np.linalg.norm(pos - w, axis=1))] for w in wp])
    times[0], times[-1] = 0.0, traj.duration
    return np.maximum(np.diff(np.maximum.accumulate(times)), 1e-2)


def plan_path(waypoints_m: np.ndarray, limits: Limits) -> SnapPath:
    """Smooth, limit-respecting path through waypoints (at rest at both ends), verified exactly."""
    wp = np.asarray(waypoints_m, dtype=float)
    if len(wp) < 2 or not np.isfinite(wp).all():
        raise InputError("a path needs at least two finite waypoints")
    path = min_snap(wp, _toppra_durations(wp, limits))
    m = path.maxima()
    k = max(
        1.0,
        m["v_xy"] / limits.v_xy_mps,
        m["v_z"] / limits.v_z_mps,
        np.sqrt(m["a"] / limits.a_mps2),
        np.cbrt(m["j"] / limits.j_mps3),
    ) * (1 + 1e-9)
    return path.stretched(k)
