"""The limits report: each drone's largest speed, acceleration and jerk, from the polynomials.

On a line stage drone i moves by ``d_i`` along s(t), so its maxima are the exact extrema of
s', s'' and s''' (taken piece by piece from the cubic profile) times |d_i|; no sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.limits import Limits
from planner.trajectory import LineStage, Trajectory

#: Relative slack for floating-point round-off when comparing with limits.
TOLERANCE = 1e-6


@dataclass(frozen=True)
class LimitsReport:
    speed_xy_mps: np.ndarray  # (N,) per drone
    speed_z_mps: np.ndarray
    accel_mps2: np.ndarray
    jerk_mps3: np.ndarray

    def maxima(self) -> dict[str, float]:
        return {
            "max_speed_xy_mps": float(self.speed_xy_mps.max(initial=0.0)),
            "max_speed_z_mps": float(self.speed_z_mps.max(initial=0.0)),
            "max_accel_mps2": float(self.accel_mps2.max(initial=0.0)),
            "max_jerk_mps3": float(self.jerk_mps3.max(initial=0.0)),
        }

    def violations(self, limits: Limits) -> list[str]:
        """One sentence per exceeded limit, naming the worst drone."""
        out = []
        for values, limit, what in (
            (self.speed_xy_mps, limits.v_xy_mps, "horizontal speed"),
            (self.speed_z_mps, limits.v_z_mps, "vertical speed"),
            (self.accel_mps2, limits.a_mps2, "acceleration"),
            (self.jerk_mps3, limits.j_mps3, "jerk"),
        ):
            worst = int(np.argmax(values))
            if values[worst] > limit * (1 + TOLERANCE):
                out.append(f"drone {worst}: {what} {values[worst]:.3f} exceeds the limit {limit:g}")
        return out


def limits_report(trajectory: Trajectory) -> LimitsReport:
    n = trajectory.drones
    vxy, vz, acc, jerk = (np.zeros(n) for _ in range(4))
    for stage in trajectory.stages:
        if not isinstance(stage, LineStage) or stage.duration_s == 0:
            continue
        d = stage.delta_m
        p = stage.profile
        s1, s2, s3 = p.max_abs(1), p.max_abs(2), p.max_abs(3)
        full = np.linalg.norm(d, axis=1)
        np.maximum(vxy, s1 * np.linalg.norm(d[:, :2], axis=1), out=vxy)
        np.maximum(vz, s1 * np.abs(d[:, 2]), out=vz)
        np.maximum(acc, s2 * full, out=acc)
        np.maximum(jerk, s3 * full, out=jerk)
    return LimitsReport(vxy, vz, acc, jerk)
