"""Geofences: where the show may fly, in the show frame, and a check that it stays there.

Inclusion polygons are checked rigorously where they are convex: a line stage stays on the
segments between its start and end points, a hold stays put, and a per-drone cubic stays inside
the convex hull of its Bézier control points, so checking those points is enough.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.trajectory import LineStage, PolyStage, Trajectory

#: Room left around the show when the planner draws the default fence.
MARGIN_M = 10.0
#: What a drone's own autopilot does when it crosses the fence (PX4's GF_ACTION choices).
FENCE_ACTIONS = ("land", "hold", "rtl", "terminate", "warn", "none")


@dataclass(frozen=True)
class Geofence:
    polygons: tuple[np.ndarray, ...]  # each (K, 2) x, y in the show frame
    inclusion: tuple[bool, ...]
    max_altitude_m: float
    action: str = "land"


def bezier_controls(stage: PolyStage) -> np.ndarray:
    """All Bézier control points (N * K * 4, 3) of a stage's cubic pieces."""
    c = stage.coeffs
    dur = np.diff(stage.breaks_s, axis=1)[..., None]
    p0 = c[:, :, 0]
    p1 = p0 + c[:, :, 1] * dur / 3
    p2 = p0 + (2 * c[:, :, 1] * dur + c[:, :, 2] * dur**2) / 3
    p3 = p0 + c[:, :, 1] * dur + c[:, :, 2] * dur**2 + c[:, :, 3] * dur**3
    return np.concatenate([p0, p1, p2, p3], axis=1).reshape(-1, 3)


def hull_points(trajectory: Trajectory) -> np.ndarray:
    """Points whose convex hulls, stage by stage, contain every position the show visits."""
    pts = []
    for st in trajectory.stages:
        if isinstance(st, PolyStage):
            pts.append(bezier_controls(st))
        elif isinstance(st, LineStage):
            pts += [st.start_m, st.end_m]
        else:
            pts.append(st.start_m)
    return np.concatenate(pts)


def default_fence(trajectory: Trajectory, limits=None) -> Geofence:
    """A box around the show, MARGIN_M out (more if the in-flight fence needs more at its speeds)."""
    margin = MARGIN_M if limits is None else max(MARGIN_M, required_margin_m(limits) + 1.0)
    pts = hull_points(trajectory)
    lo, hi = pts[:, :2].min(axis=0) - margin, pts[:, :2].max(axis=0) + margin
    box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return Geofence((box,), (True,), float(pts[:, 2].max() + margin))


def fence_violations(trajectory: Trajectory, fence: Geofence) -> list[str]:
    from matplotlib.path import Path as MplPath  # lazily: most shows have no polygon fence

    pts = hull_points(trajectory)
    out = []
    if pts[:, 2].max() > fence.max_altitude_m + 1e-9:
        out.append(f"altitude {pts[:, 2].max():.1f} m exceeds the geofence ceiling {fence.max_altitude_m:g} m")
    for k, (poly, inside) in enumerate(zip(fence.polygons, fence.inclusion)):
        within = MplPath(poly).contains_points(pts[:, :2], radius=1e-9)
        if inside and not within.all():
            out.append(
                f"the show leaves inclusion polygon {k + 1} (e.g. at x={pts[~within][0, 0]:.1f}, y={pts[~within][0, 1]:.1f})"
            )
        if not inside and within.any():
            out.append(f"the show enters exclusion polygon {k + 1}")
    return out


def required_margin_m(limits) -> float:
    """Room the in-flight layers need between a plan and its fence: a drone at the show's top
    speed must be able to stop ``PREDICTIVE_MARGIN_M`` inside it."""
    speed = limits.top_speed_mps
    return PREDICTIVE_MARGIN_M + speed * (LATENCY_S + speed / (2.0 * limits.a_mps2))


def margin_violations(trajectory: Trajectory, fence: Geofence, limits) -> list[str]:
    """The plan closer to its fence than ``required_margin_m``: the predictive layer would stop
    drones flying it."""
    speed, need = limits.top_speed_mps, required_margin_m(limits)
    pts = hull_points(trajectory)
    clearance = fence_clearance_m(pts, fence)
    worst = int(np.argmin(clearance))
    if clearance[worst] >= need:
        return []
    x, y, z = pts[worst]
    return [
        f"the show comes within {max(clearance[worst], 0.0):.1f} m of the geofence (near x={x:.1f}, y={y:.1f}, "
        f"z={z:.1f}); the in-flight fence needs {need:.1f} m there (a {PREDICTIVE_MARGIN_M:g} m margin beyond "
        f"stopping from {speed:.1f} m/s): enlarge the fence or move the show"
    ]


#: The predictive layer acts when a drone's stopping point comes this close to the fence (m).
PREDICTIVE_MARGIN_M = 2.0
#: Telemetry's age plus a command's way to the drone, assumed when predicting (s).
LATENCY_S = 0.3


def _edge_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point (n, 2) to the polygon's boundary."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    rel = points[:, None, :] - a[None, :, :]
    s = np.clip(np.einsum("nkj,kj->nk", rel, ab) / np.maximum((ab**2).sum(1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(rel - s[..., None] * ab[None], axis=2).min(axis=1)


def fence_clearance_m(points_m: np.ndarray, fence: Geofence) -> np.ndarray:
    """How far inside the fence each point (n, 3) is (negative outside): to the nearest polygon
    edge (inside an inclusion polygon, outside every exclusion one) and below the ceiling."""
    from matplotlib.path import Path as MplPath

    pts = np.atleast_2d(points_m)
    clearance = fence.max_altitude_m - pts[:, 2]
    included = None
    for poly, inclusion in zip(fence.polygons, fence.inclusion):
        edge = _edge_distance(pts[:, :2], poly)
        inside = MplPath(poly).contains_points(pts[:, :2])
        signed = np.where(inside, edge, -edge)
        if inclusion:
            included = signed if included is None else np.maximum(included, signed)
        else:
            clearance = np.minimum(clearance, -signed)
    return clearance if included is None else np.minimum(clearance, included)


def stopping_points(pos_m: np.ndarray, vel_mps: np.ndarray, decel_mps2: float, latency_s: float = LATENCY_S):
    """Where drones at ``pos_m`` moving at ``vel_mps`` could be before they stop: the latency at
    their speed, then braking at ``decel_mps2``, along their velocity."""
    speed = np.linalg.norm(vel_mps, axis=1, keepdims=True)
    return pos_m + vel_mps * (latency_s + speed / (2.0 * decel_mps2))
