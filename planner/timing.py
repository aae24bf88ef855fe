"""One shared time-scaling s(t) from 0 to 1: the time-optimal jerk-limited profile from Ruckig.

All drones of a straight-line transition follow ``p_i(t) = a_i + s(t) d_i``, so a drone's velocity,
acceleration and jerk are ``s', s'', s'''`` times its displacement ``d_i``. Limiting s by the most
constraining drone makes every drone respect its limits, and the transition is as short as the
limits allow. s is a piecewise cubic with at most 7 pieces (constant jerk in each).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from planner.errors import InputError
from planner.kernels import Kernels
from planner.limits import HEADROOM, Limits


@dataclass(frozen=True)
class Profile:
    """Piecewise cubic s(t): ``breaks_s`` (K+1,), ``coeffs`` (K, 4) ascending powers of local time."""

    breaks_s: np.ndarray
    coeffs: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.breaks_s[-1])

    def _piece(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.clip(t_s, 0.0, self.duration_s)
        k = np.clip(np.searchsorted(self.breaks_s, t, side="right") - 1, 0, len(self.coeffs) - 1)
        return k, t - self.breaks_s[k]

    def evaluate(self, t_s, derivative: int = 0) -> np.ndarray:
        """s or its derivatives at times ``t_s`` (clamped to the profile: rest outside it)."""
        t_arr = np.asarray(t_s, dtype=float)
        if len(self.coeffs) == 0:  # REST: a line nobody moves along (a way down from where all stand)
            return np.zeros_like(t_arr)
        k, tau = self._piece(t_arr)
        c = self.coeffs[k]
        if derivative == 0:
            out = c[..., 0] + tau * (c[..., 1] + tau * (c[..., 2] + tau * c[..., 3]))
        elif derivative == 1:
            out = c[..., 1] + tau * (2 * c[..., 2] + 3 * tau * c[..., 3])
        elif derivative == 2:
            out = 2 * c[..., 2] + 6 * tau * c[..., 3]
        elif derivative == 3:
            out = 6 * c[..., 3] + 0 * tau
        else:
            out = 0 * tau
        if derivative > 0:
            out = np.where((t_arr < 0) | (t_arr > self.duration_s), 0.0, out)
        return out

    def max_abs(self, derivative: int) -> float:
        """Exact maximum of |s^(derivative)| over the profile (extrema of each cubic piece)."""
        if len(self.coeffs) == 0:
            return 0.0
        dur = np.diff(self.breaks_s)
        c = self.coeffs
        if derivative == 3:
            return float(np.abs(6 * c[:, 3]).max())
        if derivative == 2:
            return float(np.maximum(np.abs(2 * c[:, 2]), np.abs(2 * c[:, 2] + 6 * c[:, 3] * dur)).max())
        if derivative == 1:
            ends = np.maximum(np.abs(c[:, 1]), np.abs(c[:, 1] + 2 * c[:, 2] * dur + 3 * c[:, 3] * dur**2))
            with np.errstate(divide="ignore", invalid="ignore"):
                tau = np.where(c[:, 3] != 0, -c[:, 2] / (3 * c[:, 3]), -1.0)
            inner = (tau > 0) & (tau < dur)
            mid = np.abs(c[:, 1] + 2 * c[:, 2] * tau + 3 * c[:, 3] * tau**2)
            return float(np.maximum(ends, np.where(inner, mid, 0.0)).max())
        raise ValueError("derivative must be 1, 2 or 3")

    def times_at(self, s: np.ndarray) -> np.ndarray:
        """The first times at which s(t) reaches each value of ``s`` (s is non-decreasing)."""
        s = np.asarray(s, dtype=float)
        if len(self.coeffs) == 0:
            return np.zeros_like(s)
        at_breaks = self.evaluate(self.breaks_s)
        k = np.clip(np.searchsorted(at_breaks, s, side="left") - 1, 0, len(self.coeffs) - 1)
        KERNELS.for_work(60 * s.size)
        return self.breaks_s[k] + _first_reach(self.coeffs[k], np.diff(self.breaks_s)[k], s.ravel()).reshape(s.shape)


def _first_reach(c, width, s):
    """Bisection to double precision for the first tau in [0, width] where the cubic c reaches s."""
    out = np.empty(len(s))
    for k in range(len(s)):
        lo, hi = 0.0, width[k]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if c[k, 0] + mid * (c[k, 1] + mid * (c[k, 2] + mid * c[k, 3])) < s[k]:
                lo = mid
            else:
                hi = mid
        out[k] = hi
    return out


KERNELS = Kernels(globals(), _first_reach={})
REST = Profile(np.zeros(1), np.zeros((0, 4)))


def unit_profile(v_max: float, a_max: float, j_max: float) -> Profile:
    """Time-optimal s: 0 -> 1 from rest to rest with |s'| <= v, |s''| <= a, |s'''| <= j."""
    if not all(np.isfinite(x) and x > 0 for x in (v_max, a_max, j_max)):
        raise InputError(
            f"limits must be positive and finite to time a transition (got v={v_max}, a={a_max}, j={j_max}); fix [limits]"
        )
    inp = InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v_max], [a_max], [j_max]
    traj = Trajectory(1)
    result = Ruckig(1).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise InputError(
            f"Ruckig could not time a transition with v={v_max:g}, a={a_max:g}, j={j_max:g} ({result}); check [limits]"
        )
    prof = traj.profiles[0][0]
    t = np.asarray(prof.t, dtype=float)
    keep = t > 0
    p, v, a, j = (
        np.asarray(x, dtype=float)[:-1][keep] if len(x) == len(t) + 1 else np.asarray(x, dtype=float)[keep]
        for x in (prof.p, prof.v, prof.a, prof.j)
    )
    breaks = np.concatenate([[0.0], np.cumsum(t[keep])])
    coeffs = np.column_stack([p, v, a / 2, j / 6])
    return Profile(breaks, coeffs)


def line_profile(delta_m: np.ndarray, limits: Limits) -> Profile:
    """The shared s(t) for drones moving by ``delta_m`` (N, 3), set by the most constraining drone,
    ``HEADROOM`` under the limits."""
    xy = np.linalg.norm(delta_m[:, :2], axis=1).max(initial=0.0)
    z = np.abs(delta_m[:, 2]).max(initial=0.0)
    full = np.linalg.norm(delta_m, axis=1).max(initial=0.0)
    if full <= 1e-12:
        return REST
    scale = 1.0 - HEADROOM
    v = scale * min(limits.v_xy_mps / xy if xy > 0 else np.inf, limits.v_z_mps / z if z > 0 else np.inf)
    return unit_profile(v, scale * limits.a_mps2 / full, scale * limits.j_mps3 / full)
