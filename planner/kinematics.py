"""The limits report: each drone's largest speed, acceleration and jerk, from the polynomials.

On a line stage drone i moves by ``d_i`` along s(t), so its maxima are the exact extrema of
s', s'' and s''' (taken piece by piece from the cubic profile) times |d_i|. On per-drone cubics the speed's critical points are the roots of a cubic,
solved for all pieces at once. No sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.limits import Limits
from planner.trajectory import LineStage, PolyStage, Trajectory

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


def cubic_roots_in(coef: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Real roots in [0, upper] of c0 + c1 t + c2 t^2 + c3 t^3 for each row of ``coef`` (P, 4);
    NaN where there is none (rows padded to 3 roots)."""
    out = np.full((len(coef), 3), np.nan)
    scale = np.abs(coef).max(axis=1, keepdims=True)
    c = np.divide(coef, scale, out=np.zeros_like(coef), where=scale > 0)
    cubic = np.abs(c[:, 3]) > 1e-9
    if cubic.any():
        cc = c[cubic]
        comp = np.zeros((len(cc), 3, 3))
        comp[:, 1, 0] = comp[:, 2, 1] = 1.0
        comp[:, :, 2] = -(cc[:, :3] / cc[:, 3:4])
        roots = np.linalg.eigvals(comp)
        out[cubic] = np.where(np.abs(roots.imag) < 1e-9, roots.real, np.nan)
    quad = ~cubic & (np.abs(c[:, 2]) > 1e-12)
    if quad.any():
        a, b, k = c[quad, 2], c[quad, 1], c[quad, 0]
        disc = b * b - 4 * a * k
        root = np.sqrt(np.where(disc >= 0, disc, np.nan))
        out[quad, 0], out[quad, 1] = (-b + root) / (2 * a), (-b - root) / (2 * a)
    lin = ~cubic & ~quad & (np.abs(c[:, 1]) > 1e-12)
    out[lin, 0] = -c[lin, 0] / c[lin, 1]
    return np.where((out >= 0) & (out <= upper[:, None]), out, np.nan)


def piece_maxima(stage: PolyStage) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per drone and piece (N, K): exact max horizontal speed, vertical speed, |acceleration|,
    |jerk| of a PolyStage; 0 on empty pieces."""
    c = stage.coeffs  # (N, K, 4, 3)
    n, k = c.shape[:2]
    dur = np.diff(stage.breaks_s, axis=1).reshape(-1)
    b0, b1, b2 = (x.reshape(-1, 3) for x in (c[:, :, 1], 2 * c[:, :, 2], 3 * c[:, :, 3]))

    def dot_xy(u, w):
        return np.einsum("ij,ij->i", u[:, :2], w[:, :2])

    # d/dt |v_xy|^2 = 2 v.v' is a cubic in t: its roots are the candidate maxima inside a piece.
    crit = cubic_roots_in(
        np.column_stack([dot_xy(b0, b1), 2 * dot_xy(b0, b2) + dot_xy(b1, b1), 3 * dot_xy(b1, b2), 2 * dot_xy(b2, b2)]),
        dur,
    )
    taus = np.column_stack([np.zeros_like(dur), dur, np.nan_to_num(crit, nan=0.0)])
    v = b0[:, None, :2] + taus[..., None] * (b1[:, None, :2] + taus[..., None] * b2[:, None, :2])
    vxy = np.linalg.norm(v, axis=-1).max(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.where(b2[:, 2] != 0, -b1[:, 2] / (2 * b2[:, 2]), 0.0)
    vertex = np.clip(np.nan_to_num(vertex), 0, dur)
    tz = np.column_stack([np.zeros_like(dur), dur, vertex])
    vz = np.abs(b0[:, None, 2] + tz * (b1[:, None, 2] + tz * b2[:, None, 2])).max(axis=1)
    a0, a1 = 2 * c[:, :, 2].reshape(-1, 3), 6 * c[:, :, 3].reshape(-1, 3)
    acc = np.maximum(np.linalg.norm(a0, axis=1), np.linalg.norm(a0 + a1 * dur[:, None], axis=1))  # |a|^2 is convex
    jerk = np.linalg.norm(a1, axis=1)
    live = (dur > 0).reshape(n, k)
    return tuple(np.where(live, x.reshape(n, k), 0.0) for x in (vxy, vz, acc, jerk))  # type: ignore[return-value]


def poly_maxima(stage: PolyStage) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per drone: exact max horizontal speed, vertical speed, |acceleration|, |jerk| of a PolyStage."""
    return tuple(x.max(axis=1) for x in piece_maxima(stage))  # type: ignore[return-value]


def limits_report(trajectory: Trajectory) -> LimitsReport:
    n = trajectory.drones
    vxy, vz, acc, jerk = (np.zeros(n) for _ in range(4))
    for stage in trajectory.stages:
        if isinstance(stage, PolyStage):
            for total, part in zip((vxy, vz, acc, jerk), poly_maxima(stage)):
                np.maximum(total, part, out=total)
            continue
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
