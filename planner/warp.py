"""Pause and resume: a jerk-limited warp of the one show clock.

Show time tau advances at a rate r of the show clock's own seconds t. Every drone stays on its
certified path p(tau), so the separation certificate holds unchanged whatever the rate does; only
the kinematics change, by the chain rule:

    v = p' r,   a = p'' r^2 + p' r',   j = p''' r^3 + 3 p'' r r' + p' r''.

A change of rate is a cubic smoothstep over T seconds (r' continuous and 0 at both ends, so the
setpoints' acceleration is continuous): |r'| <= 1.5 / T and |r''| <= 6 / T^2. A ramp is accepted
only if the warped kinematics of every drone, sampled every ``CHECK_DT_S`` over the ramp, plus the
most the next derivative's bound lets them grow between samples, stay within the show's limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.limits import Limits
from planner.trajectory import LineStage, PolyStage, Trajectory

CHECK_DT_S = 0.004
#: Ramp lengths tried, shortest first, and the delays before a pause may start (a drone braking
#: hard along its path at that instant cannot also slow its clock; a moment later it can).
RAMP_S = (2.0, 3.0, 4.5, 6.75, 10.0, 15.0)
DELAYS_S = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


@dataclass(frozen=True)
class Ramp:
    """The rate goes from ``r0`` to ``r1`` over ``duration_s``, starting at clock time ``t0_s``
    with show time ``tau0_s``."""

    t0_s: float
    tau0_s: float
    duration_s: float
    r0: float
    r1: float

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s

    @property
    def tau1_s(self) -> float:
        return self.tau0_s + self.duration_s * (self.r0 + self.r1) / 2

    def state(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """tau, r, r', r'' at clock times inside the ramp."""
        T, dr = self.duration_s, self.r1 - self.r0
        u = np.clip((np.asarray(t_s, dtype=float) - self.t0_s) / T, 0.0, 1.0)
        tau = self.tau0_s + T * (self.r0 * u + dr * (u**3 - u**4 / 2))
        return tau, self.r0 + dr * (3 * u**2 - 2 * u**3), dr * 6 * u * (1 - u) / T, dr * (6 - 12 * u) / T**2


@dataclass(frozen=True)
class Warp:
    """Show time as a function of clock time: rate 1 until the first ramp, and the last ramp's
    final rate after each. ``Warp()`` is the show as planned (tau = t)."""

    ramps: tuple[Ramp, ...] = ()

    def state(self, t_s: float) -> tuple[float, float, float, float]:
        """(tau, r, r', r'') at clock time ``t_s``."""
        tau, rate = t_s, 1.0
        for ramp in self.ramps:
            if t_s < ramp.t0_s:
                break
            if t_s <= ramp.t1_s:
                tau_, r, dr, ddr = ramp.state(t_s)
                return float(tau_), float(r), float(dr), float(ddr)
            tau, rate = ramp.tau1_s + ramp.r1 * (t_s - ramp.t1_s), ramp.r1
        return float(tau), rate, 0.0, 0.0

    def time_at(self, tau_s: float) -> float | None:
        """The clock time show time reaches ``tau_s`` at full speed after the last ramp (None if
        it never does: paused, or reached within a ramp)."""
        if not self.ramps:
            return tau_s
        last = self.ramps[-1]
        if last.r1 != 1.0 or tau_s < last.tau1_s:
            return None
        return last.t1_s + (tau_s - last.tau1_s)

    @property
    def paused(self) -> bool:
        return bool(self.ramps) and self.ramps[-1].r1 == 0.0

    def then(self, ramp: Ramp) -> Warp:
        return Warp(self.ramps + (ramp,))


def _derivatives(trajectory: Trajectory, tau: np.ndarray) -> tuple[np.ndarray, ...]:
    """p', p'' and p''' of every drone at show times ``tau`` (T,): each (T, N, 3), from the stages
    the times fall in (on a line stage, s(t)'s derivatives times each drone's displacement)."""
    n = trajectory.drones
    out = [np.zeros((len(tau), n, 3)) for _ in range(3)]
    starts = trajectory.starts_s
    k = np.clip(np.searchsorted(starts, tau, side="right") - 1, 0, len(trajectory.stages) - 1)
    for stage_index in np.unique(k):
        stage, rows = trajectory.stages[stage_index], np.flatnonzero(k == stage_index)
        local = tau[rows] - starts[stage_index]
        if isinstance(stage, LineStage):
            for d in range(3):
                out[d][rows] = stage.profile.evaluate(local, d + 1)[:, None, None] * stage.delta_m[None]
        elif isinstance(stage, PolyStage):
            drones, times = np.tile(np.arange(n), len(rows)), np.repeat(local, n)
            for d in range(3):
                out[d][rows] = stage.at(drones, times, d + 1).reshape(len(rows), n, 3)
    return tuple(out)


def warped_maxima(trajectory: Trajectory, ramp: Ramp, dt_s: float = CHECK_DT_S) -> dict[str, float]:
    """The largest acceleration and jerk of any drone over the ramp, sampled every ``dt_s``, the
    acceleration raised by what the jerk allows between samples. Speeds need no check:
    |v| = |p'| r with 0 <= r <= 1 stays within the certified path's own speeds."""
    t = np.arange(ramp.t0_s, ramp.t1_s + dt_s / 2, dt_s)
    tau, r, dr, ddr = ramp.state(t)
    d1, d2, d3 = _derivatives(trajectory, tau)
    r, dr, ddr = r[:, None, None], dr[:, None, None], ddr[:, None, None]
    acc = float(np.linalg.norm(d2 * r**2 + d1 * dr, axis=2).max(initial=0.0))
    jerk = float(np.linalg.norm(d3 * r**3 + 3 * d2 * r * dr + d1 * ddr, axis=2).max(initial=0.0))
    return {"a_mps2": acc + jerk * dt_s / 2, "j_mps3": jerk}


def within(maxima: dict[str, float], limits: Limits) -> bool:
    return maxima["a_mps2"] <= limits.a_mps2 * (1 + 1e-6) and maxima["j_mps3"] <= limits.j_mps3 * (1 + 1e-6)


def _settled(warp: Warp, t_s: float) -> float:
    """A new ramp starts once the last one has ended (the rate's derivative is then 0 again)."""
    return max(t_s, warp.ramps[-1].t1_s) if warp.ramps else t_s


def _first_within(trajectory: Trajectory, limits: Limits, ramps: list[Ramp]) -> tuple[Ramp, dict[str, float]]:
    """The first ramp whose warped kinematics stay within ``limits``, with its maxima; else the one
    with the lowest acceleration (its maxima say by how much it exceeds)."""
    best = None
    for ramp in ramps:
        maxima = warped_maxima(trajectory, ramp)
        if within(maxima, limits):
            return ramp, maxima
        if best is None or maxima["a_mps2"] < best[1]["a_mps2"]:
            best = (ramp, maxima)
    return best


def plan_pause(trajectory: Trajectory, limits: Limits, warp: Warp, t_s: float) -> tuple[Ramp, dict[str, float]]:
    """The earliest stop, commanded at clock time ``t_s``, whose warped kinematics stay within
    ``limits``, with its maxima."""
    t_s = _settled(warp, t_s)
    tau, rate, _, _ = warp.state(t_s)
    order = sorted((d + T, d, T) for d in DELAYS_S for T in RAMP_S)
    return _first_within(trajectory, limits, [Ramp(t_s + d, tau + rate * d, T, rate, 0.0) for _, d, T in order])


def plan_resume(trajectory: Trajectory, limits: Limits, warp: Warp, t_s: float) -> tuple[Ramp, dict[str, float]]:
    """The quickest return to rate 1, commanded at clock time ``t_s``."""
    t_s = _settled(warp, t_s)
    tau, rate, _, _ = warp.state(t_s)
    return _first_within(trajectory, limits, [Ramp(t_s, tau, T, rate, 1.0) for T in RAMP_S])
