"""A show's trajectories as file keypoints: whole-millisecond times, rounded Bézier controls, and
still within the show's limits.

Show files hold each drone's path as cubic Bézier segments with decimal numbers. Rounding the
control points to the millimetre moves a short segment's acceleration and jerk by up to
6 q / T^2 and 24 q / T^3 (q the rounding, T the duration), and times with sub-millisecond digits
are floored by Skybrush's encoder. So the keypoints are refitted on whole milliseconds (a cubic
Hermite piece through the exact position and velocity at each end, which reproduces a piece
that already starts and ends on whole milliseconds), rounded to the millimetre, and checked with
the same exact extrema as the show; a piece that the rounding takes over a limit, or whose
velocity or acceleration jumps where it meets its neighbour by more than ``JOIN_*``, gets finer
digits (0.1 mm, 0.01 mm, 1 µm, then full precision), so the file meets the limits the plan met.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.kinematics import TOLERANCE, piece_maxima
from planner.limits import Limits
from planner.trajectory import PolyStage, Trajectory, as_poly

#: Decimal places a coordinate may get, coarsest first; None is full float precision.
DIGITS: tuple[int | None, ...] = (3, 4, 5, 6, None)
MS = 1000.0
#: Where segments meet, the file's velocity and acceleration may jump by at most this much (what
#: millimetre rounding gives a segment of a second or more); shorter segments get finer digits.
JOIN_DV_MPS = 0.005
JOIN_DA_MPS2 = 0.05
#: Skybrush's binary show format keeps a segment's duration in 16 bits of milliseconds.
MAX_SEGMENT_MS = 60_000


@dataclass(frozen=True)
class FileKeypoints:
    """Every drone's segments as written: ``t_s`` (N, K+1) whole milliseconds (rows repeat their
    last time past their own segments), ``controls_m`` (N, K, 4, 3) Bézier points P0..P3 in the
    show frame, already rounded; ``linear`` (N, K) segments written without controls."""

    t_s: np.ndarray
    controls_m: np.ndarray
    linear: np.ndarray
    segments: np.ndarray  # (N,) segments per drone

    def stage(self) -> PolyStage:
        """The curves a reader gets back from the file, as exact cubics."""
        p0, p1, p2, p3 = (self.controls_m[:, :, k] for k in range(4))
        lin = self.linear[..., None]
        p1 = np.where(lin, p0 + (p3 - p0) / 3, p1)
        p2 = np.where(lin, p0 + 2 * (p3 - p0) / 3, p2)
        return PolyStage("file", self.t_s, bezier_coeffs(p0, p1, p2, p3, np.diff(self.t_s, axis=1)[..., None]))


def bezier_coeffs(p0, p1, p2, p3, duration_s: np.ndarray) -> np.ndarray:
    """Power-basis cubics (..., 4, 3) in local time of Bézier segments P0..P3 lasting
    ``duration_s`` (broadcast against the points); empty segments hold P0."""
    dur = np.where(duration_s > 0, duration_s, 1.0)
    coeffs = np.stack(
        [p0, 3 * (p1 - p0) / dur, 3 * (p2 - 2 * p1 + p0) / dur**2, (p3 - 3 * p2 + 3 * p1 - p0) / dur**3], -2
    )
    coeffs[..., 1:, :] *= (duration_s > 0)[..., None]
    return coeffs


def _ms_breaks(stage: PolyStage) -> tuple[np.ndarray, np.ndarray]:
    """Each drone's piece breaks rounded to whole milliseconds, repeats dropped, segments longer
    than the binary format holds cut in equal parts: (N, K+1) seconds, segments per drone."""
    ms = np.rint(stage.breaks_s * MS)
    gaps = np.diff(ms, axis=1)
    if (gaps > MAX_SEGMENT_MS).any():
        parts = np.maximum(1, np.ceil(gaps / MAX_SEGMENT_MS)).astype(int)
        width = parts.max(axis=0)  # every drone's piece k cut in as many parts: the array stays rectangular
        steps = np.concatenate(
            [np.floor(np.arange(w)[None] * gaps[:, [k]] / w) + ms[:, [k]] for k, w in enumerate(width)], axis=1
        )
        ms = np.concatenate([steps, ms[:, -1:]], axis=1)
    keep = np.ones(ms.shape, dtype=bool)
    keep[:, 1:] = ms[:, 1:] > ms[:, :-1]
    order = np.argsort(~keep, axis=1, kind="stable")
    packed = np.take_along_axis(ms, order, axis=1)
    count = keep.sum(axis=1)
    width = int(count.max())
    packed = packed[:, :width]
    last = packed[np.arange(len(packed)), count - 1]
    packed = np.where(np.arange(width)[None] < count[:, None], packed, last[:, None])
    return packed / MS, count - 1


def _states(stage: PolyStage, t_s: np.ndarray, toward: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity (N, M, 3) at times (N, M) on whole milliseconds, from the piece a
    segment starting (``toward`` +1) or ending (-1) there mostly lies in: a break rounded by up to
    half a millisecond is crossed by extending that piece, so a corner in the path (a show read
    from a file, a drone that stops) stays where the file can put it."""
    n, m = t_s.shape
    drones = np.repeat(np.arange(n), m)
    t = t_s.ravel()
    piece, _ = stage.pieces_at(drones, t + toward * (0.5 / MS + 1e-7))
    tau = (t - stage.breaks_s[drones, piece])[:, None]
    c = stage.coeffs[drones, piece]
    pos = c[:, 0] + tau * (c[:, 1] + tau * (c[:, 2] + tau * c[:, 3]))
    vel = c[:, 1] + tau * (2 * c[:, 2] + 3 * tau * c[:, 3])
    return pos.reshape(n, m, 3), vel.reshape(n, m, 3)


def _round(values: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Round each coordinate to the decimals of its level (``level`` broadcast against ``values``;
    the last level keeps full precision).
    A coordinate that already has at most 6 decimals (a show read from a file) is kept as it is,
    so that writing a show read from a file again changes nothing."""
    out = values.copy()
    level = np.broadcast_to(level, values.shape)
    for k, digits in enumerate(DIGITS):
        if digits is not None:
            here = level == k
            out[here] = np.round(values[here], digits)
    short = np.round(values, 6)
    return np.where(np.abs(short - values) < 1e-12, short, out)


def fit(trajectory: Trajectory, limits: Limits) -> FileKeypoints:
    """File keypoints for every drone: whole-millisecond times, the coarsest rounding per segment
    that keeps every segment within ``limits`` (or within what the unrounded segment already
    does, for a show that was over its limits before it was written)."""
    exact = as_poly(trajectory)
    t, segments = _ms_breaks(exact)
    p_start, v_start = _states(exact, t[:, :-1], +1.0)
    p_end, v_end = _states(exact, t[:, 1:], -1.0)
    dur = np.diff(t, axis=1)[..., None]
    ctrl = np.stack([p_start, p_start + v_start * dur / 3, p_end - v_end * dur / 3, p_end], axis=2)
    keys = np.concatenate([ctrl[:, :, 0], ctrl[:, -1:, 3]], axis=1)  # shared by neighbouring segments
    keys[:, 1:-1] = 0.5 * (ctrl[:, 1:, 0] + ctrl[:, :-1, 3])
    thirds = np.stack([(2 * ctrl[:, :, 0] + ctrl[:, :, 3]) / 3, (ctrl[:, :, 0] + 2 * ctrl[:, :, 3]) / 3], 2)
    linear = np.abs(ctrl[:, :, 1:3] - thirds).max(axis=(2, 3)) < 1e-9
    bound = _bounds(FileKeypoints(t, ctrl, linear, segments).stage(), limits)

    top = len(DIGITS) - 1
    level = np.zeros(linear.shape, dtype=np.int8)  # per segment: its controls and both its keypoints
    live = np.arange(linear.shape[1])[None] < segments[:, None]
    while True:
        key_level = np.maximum(np.pad(level, ((0, 0), (1, 0))), np.pad(level, ((0, 0), (0, 1))))
        k = _round(keys, key_level[..., None])
        inner = _round(ctrl[:, :, 1:3], level[..., None, None])
        out = FileKeypoints(
            t, np.stack([k[:, :-1], inner[:, :, 0], inner[:, :, 1], k[:, 1:]], axis=2), linear, segments
        )
        written = out.stage()
        over = np.zeros(linear.shape, dtype=bool)
        for values, limit in zip(piece_maxima(written), bound):
            over |= values > limit
        dv, da = _joins(written, segments)
        jumpy = (dv > JOIN_DV_MPS) | (da > JOIN_DA_MPS2)
        over[:, :-1] |= jumpy
        over[:, 1:] |= jumpy
        over &= live & (level < top)
        if not over.any():
            return out
        level[over] += 1


def _bounds(unrounded: PolyStage, limits: Limits) -> list[np.ndarray]:
    """Per segment (N, K): the most each quantity may reach in the file, the limits with the
    report's round-off slack, or the unrounded segment's own value where it is already higher."""
    own = piece_maxima(unrounded)
    caps = (limits.v_xy_mps, limits.v_z_mps, limits.a_mps2, limits.j_mps3)
    return [np.maximum(cap, value) * (1 + TOLERANCE) for cap, value in zip(caps, own)]


def _joins(stage: PolyStage, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The jumps in velocity and in acceleration (N, K-1) where each segment meets the next."""
    c, dur = stage.coeffs, np.diff(stage.breaks_s, axis=1)[..., None]
    v_end = c[:, :, 1] + dur * (2 * c[:, :, 2] + 3 * dur * c[:, :, 3])
    a_end = 2 * c[:, :, 2] + 6 * dur * c[:, :, 3]
    joins = np.arange(c.shape[1] - 1)[None] < segments[:, None] - 1
    dv = np.linalg.norm(v_end[:, :-1] - c[:, 1:, 1], axis=-1)
    da = np.linalg.norm(a_end[:, :-1] - 2 * c[:, 1:, 2], axis=-1)
    return np.where(joins, dv, 0.0), np.where(joins, da, 0.0)


def join_breaks(keys: FileKeypoints) -> tuple[np.ndarray, np.ndarray]:
    """Per drone: the largest jump in velocity and in acceleration where two segments meet."""
    dv, da = _joins(keys.stage(), keys.segments)
    return dv.max(axis=1, initial=0.0), da.max(axis=1, initial=0.0)
