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


def default_fence(trajectory: Trajectory) -> Geofence:
    pts = hull_points(trajectory)
    lo, hi = pts[:, :2].min(axis=0) - MARGIN_M, pts[:, :2].max(axis=0) + MARGIN_M
    box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return Geofence((box,), (True,), float(pts[:, 2].max() + MARGIN_M))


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
