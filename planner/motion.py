"""Formations that move while they are shown: turning about their own centre, beating (growing
and back), flying a path, or passing through keyframed poses.

A turn starts and ends at rest within the hold (its angle follows a time-optimal rest-to-rest
profile); a path (waypoints for the formation's centre) is a minimum-snap polynomial timed with
TOPPRA and stretched until it meets the limits exactly (``planner.waypoints``), at rest at both
ends. So the transitions into and out of a moving formation stay rest-to-rest lines. Each drone's
path is a rigid motion of its goal point, written as cubic Hermite pieces through the exact
position and velocity every ``PIECE_S`` (off the exact motion by under a millimetre, a bound the
stage carries), so what is certified and checked for limits is exactly what is flown and exported.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.errors import InputError
from planner.keypoints import bezier_coeffs
from planner.kinematics import limits_report
from planner.limits import HEADROOM, Limits
from planner.timing import unit_profile
from planner.trajectory import PolyStage, RigidStage, Trajectory
from planner.waypoints import SnapPath, min_snap, plan_path

#: Axes a formation may turn about, through its centre: z (a turntable), y (a wheel facing the audience).
AXES = {"z": np.array([0.0, 0.0, 1.0]), "y": np.array([0.0, 1.0, 0.0])}
#: Pieces match position and velocity at their joins, acceleration to within about 0.01 m/s^2.
PIECE_S = 0.2
#: Angular limits are derived this far under what the outermost drone may do, then checked exactly.
MARGIN = 0.9
#: Waypoints a formation's path may have.
MAX_WAYPOINTS = 50


@dataclass(frozen=True)
class Keyframe:
    """A pose of the whole formation at ``t_s`` into its hold, about its centre: grown by
    ``scale``, turned by ``rotate_deg`` about the motion's axis, moved by ``offset_m``."""

    t_s: float
    scale: float = 1.0
    rotate_deg: float = 0.0
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Motion:
    """How a formation moves during its hold."""

    rotate_deg_per_s: float = 0.0
    axis: str = "z"
    #: Where the formation's centre goes during the hold, as offsets (m, show frame) from where it
    #: stands: a smooth path through them from rest to rest; it stays at the last one.
    path_m: tuple[tuple[float, float, float], ...] = ()
    #: A beat: the formation grows about its centre by this fraction and back, ``pulses`` times
    #: over the hold (growing only, so no two drones come closer than the formation has them).
    pulse: float = 0.0
    pulses: int = 1
    #: Poses the formation passes through (in time order, after its own pose at 0), on a
    #: minimum-snap path for every drone timed alike, at rest at the start and at the last.
    keyframes: tuple[Keyframe, ...] = ()

    def lowest_m(self, points_m: np.ndarray) -> float:
        """The lowest height the formation at ``points_m`` reaches while it moves: through its
        waypoints, poses or beats, or its wheel's lowest point (the smooth path between
        waypoints may dip a little more: the certificate has the last word)."""
        centre = 0.5 * (points_m.min(axis=0) + points_m.max(axis=0))
        arm = points_m - centre
        if self.keyframes:
            axis = AXES.get(self.axis, AXES["z"])
            poses = [
                f.offset_m[2] + f.scale * _rotated(arm, axis, np.radians(f.rotate_deg))[:, 2] for f in self.keyframes
            ]
            return float(centre[2] + min(arm[:, 2].min(), *(p.min() for p in poses)))
        if self.pulse:
            return float(centre[2] + (1 + self.pulse) * arm[:, 2].min())
        if self.rotate_deg_per_s and self.axis != "z":
            return float(centre[2] - np.linalg.norm(arm[:, [0, 2]], axis=1).max())
        return float(points_m[:, 2].min() + min((p[2] for p in self.path_m), default=0.0))


def moving_hold(
    name: str, points_m: np.ndarray, hold_s: float, motion: Motion, limits: Limits, moving: np.ndarray | None = None
) -> PolyStage:
    """The hold of a moving formation: along its path, through its keyframes, beating, or turning. ``moving``: the rows
    of ``points_m`` that make the formation (indices or a mask; default all); the others (spares waiting at the
    staging layer) stay still, and the stage is then certified as general polynomials."""
    rows = np.arange(len(points_m)) if moving is None else np.asarray(moving)
    rows = np.flatnonzero(rows) if rows.dtype == bool else rows
    if motion.path_m:
        stage = sweeping_hold(name, points_m[rows], hold_s, motion.path_m, limits)
    elif motion.keyframes:
        stage = keyframed_hold(name, points_m[rows], hold_s, motion, limits)
    elif motion.pulse:
        stage = pulsing_hold(name, points_m[rows], hold_s, motion, limits)
    else:
        stage = turning_hold(name, points_m[rows], hold_s, motion, limits)
    if len(rows) == len(points_m):
        return stage
    breaks = np.tile(stage.breaks_s[:1], (len(points_m), 1))
    coeffs = np.zeros((len(points_m), *stage.coeffs.shape[1:]))
    coeffs[:, :, 0] = points_m[:, None]
    coeffs[rows] = stage.coeffs
    return PolyStage(name, breaks, coeffs)


def _still(name: str, points_m: np.ndarray, hold_s: float) -> RigidStage:
    coeffs = np.zeros((len(points_m), 1, 4, 3))
    coeffs[:, 0, 0] = points_m
    return RigidStage(name, np.tile([0.0, max(hold_s, 0.0)], (len(points_m), 1)), coeffs)


def sweeping_hold(name: str, points_m: np.ndarray, hold_s: float, path_m, limits: Limits) -> RigidStage:
    """Every drone on the formation's path, translated: at rest at both ends, standing at the last
    waypoint for what is left of the hold. A translation keeps every distance and the downwash
    metric, so the certificate is the formation's own, less the pieces' deviation."""
    waypoints = np.vstack([np.zeros(3), np.asarray(path_m, dtype=float)])
    if np.abs(waypoints).max() < 1e-9 or hold_s <= 0:
        return _still(name, points_m, hold_s)
    path = plan_path(waypoints, _scaled(limits, MARGIN * (1 - HEADROOM)))  # so the pieces meet them too
    for _ in range(8):
        if path.duration_s > hold_s:
            raise InputError(
                f"{name}: its path takes {path.duration_s:.1f} s at the show's limits, more than its hold_s of "
                f"{hold_s:g} s; lengthen hold_s or shorten motion.path_m"
            )
        stage = _sweep(name, points_m, path, hold_s)
        if not limits_report(Trajectory((stage,))).violations(limits):
            return stage
        path = path.stretched(1.1)
    raise InputError(f"{name}: cannot fly its path within the show's limits; shorten motion.path_m")


def pulsing_hold(name: str, points_m: np.ndarray, hold_s: float, motion: Motion, limits: Limits) -> RigidStage:
    """Every drone at ``c + (1 + pulse s(t)) (p - c)`` about the formation's centre c, s going
    0 -> 1 -> 0 ``pulses`` times on the time-optimal rest-to-rest profile, slowed to fill the
    hold. Inside a piece s is one cubic, so the pieces are exact; distances only grow, so the
    certificate is the formation's own (a rigid stage with no deviation)."""
    if not 0 < motion.pulse <= 1 or motion.pulses < 1:
        raise InputError(f"{name}: motion.pulse must be in (0, 1] and motion.pulses at least 1")
    centre = 0.5 * (points_m.min(axis=0) + points_m.max(axis=0))
    arm = points_m - centre
    reach_xy = float(np.linalg.norm(arm[:, :2], axis=1).max()) * motion.pulse
    reach_z = float(np.abs(arm[:, 2]).max()) * motion.pulse
    reach = float(np.linalg.norm(arm, axis=1).max()) * motion.pulse
    if reach <= 1e-9 or hold_s <= 0:
        return _still(name, points_m, hold_s)
    half = hold_s / (2 * motion.pulses)
    k = MARGIN * (1 - HEADROOM)
    v = k * min(limits.v_xy_mps / max(reach_xy, 1e-9), limits.v_z_mps / max(reach_z, 1e-9))
    a, j = k * limits.a_mps2 / reach, k * limits.j_mps3 / reach
    for _ in range(8):  # the exact check has the last word
        profile = unit_profile(v, a, j)
        if profile.duration_s > half:
            raise InputError(
                f"{name}: each beat of its pulse takes {2 * profile.duration_s:.1f} s at the show's limits, more "
                f"than hold_s / pulses = {2 * half:.1f} s; lengthen hold_s, or lower motion.pulse or motion.pulses"
            )
        stage = _pulse(name, centre, arm, motion, profile, half)
        if not limits_report(Trajectory((stage,))).violations(limits):
            return stage
        v, a, j = 0.8 * v, 0.8 * a, 0.8 * j
    raise InputError(f"{name}: cannot pulse within the show's limits; lower motion.pulse")


def _pulse(name: str, centre, arm, motion: Motion, profile, half: float) -> RigidStage:
    stretch = half / profile.duration_s  # the profile slowed to fill each half beat
    halves = 2 * motion.pulses
    breaks = (np.arange(halves)[:, None] * half + profile.breaks_s[None] * stretch).ravel()
    t = _piece_times(halves * half, breaks)
    k = np.minimum((t // half).astype(int), halves - 1)
    local = (t - k * half) / stretch
    out = k % 2 == 0
    s = np.where(out, profile.evaluate(local), 1.0 - profile.evaluate(local))
    rate = np.where(out, 1.0, -1.0) * profile.evaluate(local, 1) / stretch
    pos = centre + (1.0 + motion.pulse * s)[:, None, None] * arm[None]
    vel = (motion.pulse * rate)[:, None, None] * arm[None]
    stage = _pieces(name, t, pos, vel)
    return RigidStage(stage.name, stage.breaks_s, stage.coeffs, 0.0, keeps_vertical=True)


def keyframed_hold(name: str, points_m: np.ndarray, hold_s: float, motion: Motion, limits: Limits) -> PolyStage:
    """Every drone through its own place in each keyframe's pose at the keyframe's time: the
    minimum-snap spline through them (one linear system for all, as they share the times), as
    cubic pieces through its exact position and velocity every PIECE_S. The keyframes' times are
    the artist's: a formation that cannot keep them within the limits is refused with how much
    more time it needs. A pose may bring drones closer, so the stage is certified as general
    polynomials (what is certified is the pieces, exactly as flown)."""
    frames = (Keyframe(0.0), *motion.keyframes)
    times = np.array([f.t_s for f in frames])
    if np.any(np.diff(times) <= 0) or times[-1] > hold_s:
        raise InputError(f"{name}: keyframes must come in time order, after 0 and by hold_s ({hold_s:g} s)")
    axis = AXES[motion.axis]
    centre = 0.5 * (points_m.min(axis=0) + points_m.max(axis=0))
    arm = points_m - centre
    poses = np.stack(
        [centre + np.asarray(f.offset_m) + f.scale * _rotated(arm, axis, np.radians(f.rotate_deg)) for f in frames]
    )
    n = len(points_m)
    path = min_snap(poses.reshape(len(frames), 3 * n), np.diff(times))
    t = _piece_times(path.duration_s, path.breaks_s)
    if hold_s > path.duration_s + 1e-9:
        t = np.append(t, hold_s)  # at rest in the last pose
    pos, vel = (path.evaluate(t, d).reshape(len(t), n, 3) for d in (0, 1))
    stage = _pieces(name, t, pos, vel)
    report = limits_report(Trajectory((stage,)))
    if problems := report.violations(limits):
        m = report.maxima()
        k = max(
            m["max_speed_xy_mps"] / limits.v_xy_mps,
            m["max_speed_z_mps"] / limits.v_z_mps,
            np.sqrt(m["max_accel_mps2"] / limits.a_mps2),
            np.cbrt(m["max_jerk_mps3"] / limits.j_mps3),
        )
        k = max(np.ceil(k * 100) / 100, 1.01)
        raise InputError(
            f"{name}: its keyframes come too fast for the show's limits ({problems[0]}); give them about "
            f"{k:.2f} times their t_s (the last at {k * times[-1]:.1f} s), or ask less of each"
        )
    return stage


def _rotated(arm: np.ndarray, axis: np.ndarray, theta) -> np.ndarray:
    """Rodrigues: R(theta) v = v cos + (k x v) sin + k (k . v)(1 - cos), for the rows of ``arm``
    (N, 3) at one angle, or at each of T angles: (T, N, 3)."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta)[..., None, None], np.sin(theta)[..., None, None]
    return arm * c + np.cross(axis, arm) * s + np.outer(arm @ axis, axis) * (1 - c)


def _scaled(limits: Limits, k: float) -> Limits:
    fields = ("v_xy_mps", "v_z_mps", "a_mps2", "j_mps3")
    return replace(limits, **{f: getattr(limits, f) * k for f in fields})


def _sweep(name: str, points_m: np.ndarray, path: SnapPath, hold_s: float) -> RigidStage:
    t = _piece_times(path.duration_s, path.breaks_s)
    moving = len(t)
    if hold_s > path.duration_s + 1e-9:
        t = np.append(t, hold_s)  # standing at the end: one piece at rest
    offset, velocity = path.evaluate(t), path.evaluate(t, 1)
    n = len(points_m)
    stage = _pieces(name, t, points_m[None] + offset[:, None], np.broadcast_to(velocity[:, None], (len(t), n, 3)))
    # Hermite's remainder: |e| <= sqrt(3) h^4 / 384 max|p(4)|, where p(4) is the path's own fourth
    # derivative (a cubic per axis on each of its segments).
    h = float(np.diff(t[:moving]).max())
    deviation = np.sqrt(3) * h**4 / 384 * _max_fourth(path)
    return RigidStage(stage.name, stage.breaks_s, stage.coeffs, deviation, keeps_vertical=True)


def _max_fourth(path: SnapPath) -> float:
    """A bound on the norm of the path's fourth derivative: the norm of each axis's own maximum,
    from its values at the segments' ends and its critical points."""
    worst = np.zeros(3)
    for k, seg in enumerate(path.derivative(4)):  # seg: (4, 3), ascending powers: a cubic per axis
        dur = path.breaks_s[k + 1] - path.breaks_s[k]
        for d in range(3):
            p = seg[::-1, d]
            crit = np.roots(np.polyder(p)) if np.any(p[:-1]) else np.array([])
            inside = crit.real[(np.abs(crit.imag) < 1e-12) & (crit.real > 0) & (crit.real < dur)]
            worst[d] = max(worst[d], float(np.abs(np.polyval(p, np.concatenate([[0.0, dur], inside]))).max()))
    return float(np.linalg.norm(worst))


def _angle_limits(motion: Motion, radius: float, limits: Limits) -> tuple[float, float, float]:
    """Largest angular speed, acceleration and jerk that keep the outermost drone (``radius``)
    within the limits: speed r w, acceleration r sqrt(a^2 + w^4), jerk r (j + w^3 + 3 w a)."""
    v = min(limits.v_xy_mps, limits.v_z_mps) if motion.axis == "y" else limits.v_xy_mps
    scale = MARGIN * (1 - HEADROOM)
    v, a, j = scale * v / radius, scale * limits.a_mps2 / radius, scale * limits.j_mps3 / radius
    w = min(np.radians(abs(motion.rotate_deg_per_s)), v, np.sqrt(0.5 * a), np.cbrt(0.3 * j))
    alpha = min(np.sqrt(a * a - w**4), (0.6 * j - w**3) / (3 * w))
    return w, alpha, j - w**3 - 3 * w * alpha


def _largest_turn(w: float, alpha: float, zeta: float, hold_s: float) -> float:
    """The largest angle a rest-to-rest turn with these limits covers in ``hold_s`` (bisection on
    the time-optimal profile's duration, which grows with the angle)."""
    lo, hi = 0.0, w * hold_s
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if mid > 0 and unit_profile(w / mid, alpha / mid, zeta / mid).duration_s > hold_s:
            hi = mid
        else:
            lo = mid
    return lo


def turning_hold(name: str, points_m: np.ndarray, hold_s: float, motion: Motion, limits: Limits) -> PolyStage:
    """The hold of a formation turning about its centre: every drone on its own cubics, starting
    at ``points_m`` and ending where the turn leaves it, at rest at both ends."""
    if motion.axis not in AXES:
        raise InputError(f"{name}: motion axis {motion.axis!r} is not known; use one of {', '.join(AXES)}")
    axis = AXES[motion.axis]
    centre = 0.5 * (points_m.min(axis=0) + points_m.max(axis=0))
    arm = points_m - centre
    radial = arm - np.outer(arm @ axis, axis)
    radius = float(np.linalg.norm(radial, axis=1).max())
    if radius <= 1e-9 or hold_s <= 0 or motion.rotate_deg_per_s == 0:  # nothing turns: a hold
        return _still(name, points_m, hold_s)
    w, alpha, zeta = _angle_limits(motion, radius, limits)
    for _ in range(8):  # the exact check has the last word; slow down until it agrees
        turn = _largest_turn(w, alpha, zeta, hold_s)
        stage = _turn(name, centre, arm, axis, radius, turn, (w, alpha, zeta), hold_s, np.sign(motion.rotate_deg_per_s))
        if not limits_report(Trajectory((stage,))).violations(limits):
            return stage
        w, alpha, zeta = 0.8 * w, 0.8 * alpha, 0.8 * zeta
    raise InputError(f"{name}: cannot turn within the show's limits; lower motion.rotate_deg_per_s")


def _turn(name, centre, arm, axis, radius, turn, angle_limits, hold_s, sign) -> RigidStage:
    w, alpha, zeta = angle_limits
    profile = unit_profile(w / turn, alpha / turn, zeta / turn) if turn > 0 else None
    # Piece breaks on the angle profile's own breaks too: inside a piece the angle is one cubic.
    t = _piece_times(hold_s, profile.breaks_s if profile is not None else ())
    s = profile.evaluate(t) if profile else np.zeros_like(t)
    theta, omega = sign * turn * s, sign * turn * (profile.evaluate(t, 1) if profile else np.zeros_like(t))
    rotated = _rotated(arm, axis, theta)
    velocity = omega[:, None, None] * np.cross(axis, rotated)
    stage = _pieces(name, t, centre + rotated, velocity)
    # Hermite's remainder: |e| <= sqrt(3) h^4 / 384 max|p(4)|, and for p = R(theta(t)) a with theta
    # one cubic in the piece, |p(4)| <= r (4 w z + 3 a^2 + 6 w^2 a + w^4).
    if profile is not None:
        w, alpha, zeta = (turn * profile.max_abs(k) for k in (1, 2, 3))
    fourth = radius * (4 * w * zeta + 3 * alpha**2 + 6 * w**2 * alpha + w**4)
    deviation = np.sqrt(3) * float(np.diff(t).max()) ** 4 / 384 * fourth
    return RigidStage(stage.name, stage.breaks_s, stage.coeffs, deviation, keeps_vertical=bool(axis[2] == 1.0))


def _piece_times(duration_s: float, breaks_s=()) -> np.ndarray:
    """Piece ends every PIECE_S and at the motion's own breaks (inside a piece the motion is one
    polynomial), the last exactly at ``duration_s``."""
    steps = max(1, int(np.ceil(duration_s / PIECE_S)))
    t = np.linspace(0.0, duration_s, steps + 1)
    t = np.unique(np.concatenate([t, np.clip(np.asarray(breaks_s, dtype=float), 0.0, duration_s)]))
    t = t[np.r_[True, np.diff(t) > 1e-9]]
    t[-1] = duration_s
    return t


def _pieces(name: str, t: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> PolyStage:
    """Cubic Hermite pieces through positions and velocities (T, N, 3) at times (T,)."""
    dt = np.diff(t)[:, None, None]
    p0, p1 = pos[:-1], pos[1:]
    coeffs = bezier_coeffs(p0, p0 + vel[:-1] * dt / 3, p1 - vel[1:] * dt / 3, p1, dt)  # (K, N, 4, 3)
    return PolyStage(name, np.tile(t, (pos.shape[1], 1)), coeffs.transpose(1, 0, 2, 3))
