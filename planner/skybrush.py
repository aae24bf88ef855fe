"""Skybrush's formats: compiled shows (``.skyc``) and CSV exports, both ZIP archives.

Skybrush's frame is ``nwu``: X forward (the show's orientation), Y left, Z up. Ours is x right as
the audience sees it, y away from the audience, z up; so X = y, Y = -x. Conversion happens here
and nowhere else. Everything works on bytes; the command line reads and writes the files.
"""

from __future__ import annotations

import base64
import copy
import csv
import io
import json
import math
import re
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from planner import budget
from planner.archive import Archive
from planner.errors import InputError
from planner.fields import Fields, is_number
from planner.frame import Frame
from planner.geofence import FENCE_ACTIONS, Geofence, default_fence
from planner.keypoints import FileKeypoints, bezier_coeffs, fit
from planner.kinematics import cubic_roots_in, limits_report
from planner.lightcode import decode, encode
from planner.lights import LightProgram
from planner.limits import RANGES, Limits
from planner.separation import certify
from planner.show import Phase, Show
from planner.trajectory import PolyStage, Trajectory

#: Positions are written in millimetres; the curve then stays within this of ours.
SKYC_TOLERANCE_M = 0.001
CSV_HEADER = ["Time [msec]", "x [m]", "y [m]", "z [m]", "Red", "Green", "Blue"]


def to_nwu(p: np.ndarray) -> np.ndarray:
    return np.stack([p[..., 1], -p[..., 0], p[..., 2]], axis=-1)


def from_nwu(p: np.ndarray) -> np.ndarray:
    return np.stack([-p[..., 1], p[..., 0], p[..., 2]], axis=-1)


# --- reading ---------------------------------------------------------------------------------


class _Archive(Archive):
    def __init__(self, data: bytes, source: str) -> None:
        super().__init__(data, source, "a Skybrush show (.skyc) or CSV export (.zip)")

    def json(self, name: str, where: str):
        if name not in self.names:
            raise self.fail(where, f"refers to {name!r}, which is not in the archive")
        try:
            return json.loads(self.read(name))
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
            raise self.fail(name, "is not valid JSON; export the show again") from None

    def resolve(self, node, where: str, depth: int = 0):
        """Inline every {"$ref": "./path#"} (relative to the archive root)."""
        if depth > 20:
            raise self.fail(where, "has $ref references nested too deep (a cycle?)")
        if isinstance(node, dict):
            if set(node) == {"$ref"}:
                target = str(node["$ref"]).split("#")[0].lstrip("./")
                return self.resolve(self.json(target, where), target, depth + 1)
            return {k: self.resolve(v, f"{where}.{k}", depth) for k, v in node.items()}
        if isinstance(node, list) and node and isinstance(node[0], dict):  # lists of numbers hold no $ref
            return [self.resolve(v, f"{where}[{i}]", depth) for i, v in enumerate(node)]
        return node


def _vec(value, where: str, fail) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise fail(where, f"{value!r} is not a list of numbers") from None
    if arr.shape != (3,):
        raise fail(where, f"must be [x, y, z], got {value!r}")
    if not np.isfinite(arr).all():
        raise fail(where, "holds NaN or infinite coordinates; fix the show in its editor")
    if np.abs(arr).max() > budget.MAX_COORD_M:
        raise fail(
            where, f"{value!r} is more than {budget.MAX_COORD_M:g} m from the origin; fix the show in its editor"
        )
    return arr


@dataclass(frozen=True)
class Keypoints:
    """One drone's trajectory as Skybrush stores it (nwu, times after ``takeoff_s``)."""

    takeoff_s: float
    t_s: np.ndarray  # (K,) strictly increasing
    pos_m: np.ndarray  # (K, 3)
    controls_m: np.ndarray  # (K, 2, 3): the Bézier controls of the segment ending at each keypoint
    n_controls: np.ndarray  # (K,) 0, 1 or 2; 0 for the first keypoint

    def pieces(self) -> tuple[np.ndarray, np.ndarray]:
        """Absolute piece breaks (K,) and power-basis cubics (K-1, 4, 3) in local time, show frame."""
        p0, p3 = self.pos_m[:-1], self.pos_m[1:]
        n, q = self.n_controls[1:, None], self.controls_m[1:]
        c1 = np.where(n == 0, p0 + (p3 - p0) / 3, np.where(n == 1, p0 + 2 * (q[:, 0] - p0) / 3, q[:, 0]))
        c2 = np.where(n == 0, p0 + 2 * (p3 - p0) / 3, np.where(n == 1, p3 + 2 * (q[:, 0] - p3) / 3, q[:, 1]))
        return self.takeoff_s + self.t_s, from_nwu(bezier_coeffs(p0, c1, c2, p3, np.diff(self.t_s)[:, None]))


def _first(ok: np.ndarray) -> int:
    return int(np.argmin(ok))


def validate_trajectory(traj: dict, where: str, fail) -> Keypoints:
    """The skyc rules: version 1, times strictly increasing, at most two controls, none on the first.

    Checked on whole arrays (a show has millions of keypoints); the message names the first bad one."""
    if not isinstance(traj, dict):
        raise fail(where, "must be an object with version and points")
    if traj.get("version", 1) != 1:
        raise fail(f"{where}.version", f"{traj.get('version')!r} is not supported; dls reads trajectory version 1")
    points = traj.get("points")
    if not isinstance(points, list) or not points:
        raise fail(f"{where}.points", "is missing or empty; every drone needs at least one keypoint")
    takeoff = traj.get("takeoffTime", 0.0)
    if not is_number(takeoff) or not 0 <= takeoff <= budget.MAX_SHOW_S:
        raise fail(f"{where}.takeoffTime", f"{takeoff!r} is not a time of 0 to {budget.MAX_SHOW_S:g} seconds")
    shaped = np.array([isinstance(p, list) and len(p) in (2, 3) and not isinstance(p[0], bool) for p in points])
    if not shaped.all():
        raise fail(f"{where}.points[{_first(shaped)}]", "must be [time, [x, y, z], controls]")
    times = [p[0] for p in points]
    ok = np.array([is_number(t) and 0 <= takeoff + t <= budget.MAX_SHOW_S for t in times])
    if not ok.all():
        k = _first(ok)
        raise fail(
            f"{where}.points[{k}]",
            f"time {times[k]!r} is not within the show (0 to {budget.MAX_SHOW_S:g} s after the start)",
        )
    t = np.array(times, dtype=float)
    rising = np.diff(t) > 0
    if not rising.all():
        k = _first(rising) + 1
        raise fail(
            f"{where}.points[{k}]",
            f"time {t[k]:g} s does not come after {t[k - 1]:g} s; keypoint times must strictly increase",
        )
    pos = _vectors([p[1] for p in points], [f"{where}.points[{k}] position" for k in range(len(points))], fail)
    controls = [p[2] if len(p) == 3 else [] for p in points]
    listed = np.array([isinstance(c, list) and len(c) <= 2 for c in controls])
    if not listed.all():
        raise fail(
            f"{where}.points[{_first(listed)}]",
            "has more than two control points; a segment is at most a cubic Bézier",
        )
    if controls[0]:
        raise fail(f"{where}.points[0]", "the first keypoint has control points; it must have none")
    n = np.array([len(c) for c in controls])
    flat = [q for c in controls for q in c]
    owners = np.repeat(np.arange(len(points)), n)
    ctrl = np.zeros((len(points), 2, 3))
    if flat:
        values = _vectors(flat, [f"{where}.points[{k}] control" for k in owners], fail)
        slot = np.arange(len(flat)) - np.repeat(np.cumsum(n) - n, n)
        ctrl[owners, slot] = values
    return Keypoints(float(takeoff), t, pos, ctrl, n)


def _vectors(values: list, names: list[str], fail) -> np.ndarray:
    """(K, 3) coordinates, each finite and near the origin, or the first bad one named."""
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (len(values), 3):
        for value, name in zip(values, names):
            _vec(value, name, fail)
    good = np.isfinite(arr).all(axis=1) & (np.abs(np.nan_to_num(arr, nan=np.inf)) <= budget.MAX_COORD_M).all(axis=1)
    if not good.all():
        k = _first(good)
        _vec(values[k], names[k], fail)
    return arr


def _hold(pos_m: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """One piece that stays at ``pos_m`` from t0 to t1."""
    coeffs = np.zeros((1, 4, 3))
    coeffs[0, 0] = pos_m
    return np.array([t0, t1]), coeffs


def _end_of(breaks: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    return sum(coeffs[-1, p] * (breaks[-1] - breaks[-2]) ** p for p in range(4))


def _pack(per_drone: list[tuple[np.ndarray, np.ndarray]], duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-drone pieces (absolute breaks (m+1,), cubics (m, 4, 3), m >= 1) into padded PolyStage
    arrays from 0 to ``duration``: a drone waits at its first point before it and at its last after."""
    rows = []
    for breaks, coeffs in per_drone:
        if breaks[0] > 0:
            b, c = _hold(coeffs[0, 0], 0.0, breaks[0])
            breaks, coeffs = np.r_[b[0], breaks], np.concatenate([c, coeffs])
        if breaks[-1] < duration:
            b, c = _hold(_end_of(breaks, coeffs), breaks[-1], duration)
            breaks, coeffs = np.r_[breaks, b[1]], np.concatenate([coeffs, c])
        rows.append((breaks, coeffs))
    k = max(len(c) for _, c in rows)
    out_breaks = np.full((len(rows), k + 1), duration)
    out_coeffs = np.zeros((len(rows), k, 4, 3))
    for i, (breaks, coeffs) in enumerate(rows):
        m = len(coeffs)
        out_breaks[i, : m + 1] = breaks
        out_coeffs[i, :m] = coeffs
        out_coeffs[i, m:, 0] = _end_of(breaks, coeffs)
    return out_breaks, out_coeffs


def _colour_at(t: np.ndarray, c: np.ndarray, query: np.ndarray, side: str) -> np.ndarray:
    """One drone's colour (float RGB) at ``query`` from its keyframes: the value just before each
    query time (``side="left"``) or just after it (``"right"``); a step is a time listed more than once."""
    k = np.searchsorted(t, query, side=side)
    lo, hi = np.clip(k - 1, 0, len(t) - 1), np.clip(k, 0, len(t) - 1)
    span = t[hi] - t[lo]
    w = np.divide(query - t[lo], span, out=np.zeros_like(query), where=span > 0)
    return (1 - w)[:, None] * c[lo].astype(float) + w[:, None] * c[hi].astype(float)


def _merge_lights(programs: list[tuple[np.ndarray, np.ndarray]], source: str) -> LightProgram:
    """Per-drone keyframes on one shared timeline. Where any drone steps, the shared time is listed
    twice: every drone's colour just before it, then just after it."""
    times = np.unique(np.concatenate([t for t, _ in programs]))
    steps = np.zeros(len(times), dtype=bool)
    for t, _ in programs:
        steps[np.searchsorted(times, t[1:][t[1:] == t[:-1]])] = True
    shared = np.repeat(times, 1 + steps)
    if len(shared) * len(programs) > budget.MAX_LIGHT_CELLS:
        raise InputError(
            f"{source}: {len(programs)} drones' lights change at {len(shared)} distinct times, more than dls reads "
            f"({budget.MAX_LIGHT_CELLS} in all); simplify the light programs"
        )
    before = np.r_[shared[1:] == shared[:-1], False]  # first copy of a step time
    colors = np.zeros((len(shared), len(programs), 3), dtype=np.uint8)
    for d, (t, c) in enumerate(programs):
        left, right = _colour_at(t, c, shared, "left"), _colour_at(t, c, shared, "right")
        colors[:, d] = np.rint(np.where(before[:, None], left, right))
    return LightProgram(shared, colors)


def _finish(
    name: str,
    frame: Frame | None,
    limits: Limits,
    stage: PolyStage,
    lights: LightProgram,
    homes: np.ndarray,
    phases: tuple[Phase, ...],
    fence: Geofence | None,
) -> Show:
    traj = Trajectory((stage,))
    return Show(
        name,
        traj,
        lights,
        homes,
        limits,
        frame,
        phases,
        certify(traj, limits.min_separation_m, limits.downwash_ratio),
        limits_report(traj),
        (),
        fence or default_fence(traj),
    )


def read_skyc(data: bytes, source: str) -> Show:
    arc = _Archive(data, source)
    if "show.json" not in arc.names:
        raise arc.fail("show.json", "is missing; a .skyc archive has show.json at its root")
    raw = arc.json("show.json", "show.json")
    if isinstance(raw, dict) and set(raw) == {"$ref"}:
        raw = arc.resolve(raw, "show.json")
    # Drones are resolved one by one below, so a large show is never held twice.
    top = (
        {k: v if k == "swarm" else arc.resolve(v, f"show.json.{k}") for k, v in raw.items()}
        if isinstance(raw, dict)
        else raw
    )
    doc = Fields(source, "show.json", top, "json")
    if doc.get("version") != 1:
        raise arc.fail(
            "show.json version", f"{doc.get('version')!r} is not supported; dls reads Skybrush show version 1"
        )
    swarm = arc.resolve(doc.get("swarm", required=True), "swarm")
    if not isinstance(swarm, dict):
        raise arc.fail("swarm", "must be an object with a list of drones")
    drones = swarm.get("drones")
    if not isinstance(drones, list) or not drones:
        raise arc.fail("swarm.drones", "is missing or empty; a show needs at least one drone")
    budget.check_drones(len(drones), f"{source}: swarm.drones")
    parsed, keypoints, kept_drones = [], 0, []
    for d, drone in enumerate(drones):
        where = f"swarm.drones[{d}]"
        drone = arc.resolve(drone, where)
        settings = drone.get("settings") if isinstance(drone, dict) else None
        if not isinstance(settings, dict) or "trajectory" not in settings:
            raise arc.fail(where, "has no settings.trajectory")
        keys = validate_trajectory(settings["trajectory"], f"{where}.trajectory", arc.fail)
        keypoints += len(keys.t_s)
        if keypoints > budget.MAX_PIECES:
            raise arc.fail(
                "swarm.drones",
                f"has more than {budget.MAX_PIECES} keypoints (by drone {d + 1}), more than dls reads; "
                "simplify the trajectories in the show's editor",
            )
        home = _vec(settings.get("home", list(keys.pos_m[0])), f"{where}.settings.home", arc.fail)
        parsed.append((keys, home, settings.get("lights")))
        kept_drones.append(_kept_drone(drone))
    longest = max(len(k.t_s) for k, _, _ in parsed) + 2
    if longest * len(parsed) > budget.MAX_PIECES:
        raise arc.fail(
            "swarm.drones",
            f"{len(parsed)} drones with up to {longest} keypoints each is more than dls reads "
            f"({budget.MAX_PIECES} in all); simplify the trajectories in the show's editor",
        )
    end = max(k.takeoff_s + k.t_s[-1] for k, _, _ in parsed)
    per_drone, programs = [], []
    for d, (keys, _, lights) in enumerate(parsed):
        single = len(keys.t_s) == 1
        per_drone.append(_hold(from_nwu(keys.pos_m[0]), 0.0, max(end, 1e-3)) if single else keys.pieces())
        if isinstance(lights, dict) and "data" in lights:
            try:
                raw = base64.b64decode(lights["data"], validate=True)
            except (ValueError, TypeError):
                raise arc.fail(f"swarm.drones[{d}].settings.lights.data", "is not base64") from None
            programs.append(decode(raw, f"{source}: swarm.drones[{d}].settings.lights", until_s=end))
        else:
            programs.append((np.array([0.0]), np.zeros((1, 3), dtype=np.uint8)))
    homes = [from_nwu(home) for _, home, _ in parsed]
    breaks, coeffs = _pack(per_drone, max(end, 1e-3))
    stage = PolyStage("show", breaks, coeffs)
    settings = doc.table("settings")
    validation = settings.table("validation")
    base = Limits()

    def limit(key: str, field: str, default: float) -> float:
        lo, hi = RANGES[field]
        return validation.number(key, default, minimum=lo, maximum=hi)

    limits = Limits(
        v_xy_mps=limit("maxVelocityXY", "v_xy_mps", base.v_xy_mps),
        v_z_mps=limit("maxVelocityZ", "v_z_mps", base.v_z_mps),
        a_mps2=limit("maxAccelerationXY", "a_mps2", base.a_mps2),
        j_mps3=base.j_mps3,
        min_separation_m=limit("minDistance", "min_separation_m", base.min_separation_m),
    )
    location = doc.table("environment").table("location")
    origin = location.get("origin")
    frame = None  # a show without a location stays without one: flying it needs --origin
    if origin is not None:
        if not isinstance(origin, list) or len(origin) not in (2, 3) or not all(is_number(v) for v in origin):
            raise location.fail("origin", f"{origin!r} is not [lat, lon] or [lat, lon, alt]", "export the show again")
        lat, lon, alt = origin[0] / 1e7, origin[1] / 1e7, (origin[2] / 1e3 if len(origin) > 2 else 0.0)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -500 <= alt <= 9000):
            raise location.fail(
                "origin",
                f"{origin!r} is not a place on Earth",
                "give latitude and longitude in 1e-7 degrees, altitude in mm",
            )
        frame = Frame(lat, lon, alt, location.number("orientation", 0.0, minimum=-360.0, maximum=360.0))
    title = doc.table("meta").text("title") or Path(source).stem
    cues = settings.get("cues") or {}
    items = cues.get("items", []) if isinstance(cues, dict) else []
    if not isinstance(items, list):
        raise settings.fail("cues.items", "must be a list of cues", "export the show again")
    marks = []
    for k, c in enumerate(items):
        cue = Fields(source, f"show.json.settings.cues.items[{k}]", c, "json")
        t = cue.number("time", 0.0, minimum=0.0, maximum=budget.MAX_SHOW_S, unit="seconds")
        marks.append((t, cue.text("name") or f"cue {k + 1}"))
    phases = _cue_phases(marks, stage.duration_s)
    fence = _read_geofence(settings, source)
    kept = {
        "show": {k: v for k, v in top.items() if k != "swarm"}
        | {"swarm": {k: v for k, v in swarm.items() if k != "drones"}},
        "drones": kept_drones,
        "fence": "file" if fence is not None else "default",
    }
    show = _finish(str(title), frame, limits, stage, _merge_lights(programs, source), np.array(homes), phases, fence)
    return replace(show, source={"skybrush": kept})


def _kept_drone(drone: dict) -> dict:
    """A drone's entry without what dls reads and writes itself (its keypoints and light program)."""
    settings = dict(drone.get("settings") or {})
    settings["trajectory"] = {k: v for k, v in settings["trajectory"].items() if k != "points"}
    if isinstance(settings.get("lights"), dict):
        settings["lights"] = {k: v for k, v in settings["lights"].items() if k != "data"}
    return dict(drone, settings=settings)


def _cue_phases(marks: list[tuple[float, str]], duration_s: float) -> tuple[Phase, ...]:
    """The show cut at its cues, each phase named for the cue that starts it."""
    marks = sorted((t, name) for t, name in marks if t < duration_s)
    if not marks or marks[0][0] > 0:
        marks.insert(0, (0.0, "start"))
    ends = [t for t, _ in marks[1:]] + [duration_s]
    return tuple(Phase(name, "show", t0, t1) for (t0, name), t1 in zip(marks, ends) if t1 > t0)


def _read_geofence(settings: Fields, source: str) -> Geofence | None:
    """The show's own geofence (settings.geofence), in the show frame; None if it has none."""
    g = settings.table("geofence")
    polygons = g.get("polygons")
    if not polygons:
        return None
    if not isinstance(polygons, list):
        raise g.fail("polygons", "must be a list of polygons", "export the show again")
    shapes, inclusion = [], []
    for k, poly in enumerate(polygons):
        where = f"show.json.settings.geofence.polygons[{k}]"
        item = Fields(source, where, poly, "json")
        points = item.get("points", required=True)
        try:
            xyz = np.asarray([list(p) + [0.0] * (3 - len(p)) for p in points], dtype=float)
        except (TypeError, ValueError):
            xyz = np.zeros((0, 3))
        if xyz.ndim != 2 or len(xyz) < 3 or not np.isfinite(xyz).all() or np.abs(xyz).max() > budget.MAX_COORD_M:
            raise item.fail("points", "is not a list of 3 or more [x, y] points", "export the show again")
        shapes.append(from_nwu(xyz)[:, :2])
        inclusion.append(bool(item.get("isInclusion", True)))
    validation = settings.table("validation")
    top = validation.number("maxAltitude", budget.MAX_COORD_M, minimum=0.0, maximum=budget.MAX_COORD_M)
    action = g.get("action", "land")
    return Geofence(tuple(shapes), tuple(inclusion), float(top), action if action in FENCE_ACTIONS else "land")


def with_given_fence(show: Show, fence: Geofence) -> Show:
    """The show with a geofence the operator gave: written into the file on export."""
    kept = dict((show.source or {}).get("skybrush") or {})
    source = dict(show.source or {}, skybrush=dict(kept, fence="given")) if kept else show.source
    return replace(show, geofence=fence, source=source)


# --- what Skybrush's firmware derives from a trajectory (libskybrush, trajectory stats) ---------

#: libskybrush's takeoff model: a climb of 2.5 m at up to 2 m/s with 4 m/s^2 (stopping at the top);
#: the landing: switch to land mode 2.5 m above the end of the last vertical descent.
FIRMWARE_MIN_ASCENT_M = 2.5
FIRMWARE_TAKEOFF_SPEED_MPS = 2.0
FIRMWARE_TAKEOFF_ACCEL_MPS2 = 4.0
FIRMWARE_PREFERRED_DESCENT_M = 2.5
FIRMWARE_VERTICALITY_M = 0.05


def _travel_time_s(distance: float, speed: float, accel: float) -> float:
    """Accelerate, cruise, decelerate over ``distance`` from rest to rest."""
    t1 = speed / accel
    if distance >= accel * t1 * t1:
        return 2 * t1 + (distance - accel * t1 * t1) / speed
    return 2 * math.sqrt(distance / accel)


def _first_crossing(stage: PolyStage, level: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per drone, the first time its height reaches ``level`` (N,) within the pieces ``mask`` (N, K)."""
    n, k = mask.shape
    dur = np.diff(stage.breaks_s, axis=1)
    z = stage.coeffs[..., 2].copy()  # (N, K, 4)
    z[..., 0] -= level[:, None]
    roots = cubic_roots_in(z.reshape(-1, 4), dur.reshape(-1)).reshape(n, k, 3)
    roots = np.where(np.abs(z[..., 0:1]) < 1e-9, 0.0, roots)  # already there at the piece's start
    first = np.where(mask[..., None] & ~np.isnan(roots), roots, np.inf).min(axis=2)
    return (stage.breaks_s[:, :-1] + first).min(axis=1)


def firmware_takeoff_s(keys: FileKeypoints) -> np.ndarray:
    """When libskybrush would send each drone its takeoff command (may be negative: before the show)."""
    stage = keys.stage()
    live = np.arange(keys.linear.shape[1])[None] < keys.segments[:, None]
    above = _first_crossing(stage, stage.coeffs[:, 0, 0, 2] + FIRMWARE_MIN_ASCENT_M, live)
    return above - _travel_time_s(FIRMWARE_MIN_ASCENT_M, FIRMWARE_TAKEOFF_SPEED_MPS, FIRMWARE_TAKEOFF_ACCEL_MPS2)


def firmware_landing_s(keys: FileKeypoints) -> np.ndarray:
    """When libskybrush would switch each drone to land mode: in its final run of vertically
    descending segments, where it is 2.5 m above that run's end (or at the run's start)."""
    p = keys.controls_m
    start, end = p[:, :, 0], p[:, :, 3]
    dxy = np.abs(start[..., :2] - end[..., :2])
    dz = start[..., 2] - end[..., 2]
    live = np.arange(p.shape[1])[None] < keys.segments[:, None]
    vertical = (dz >= 0) & (dxy <= FIRMWARE_VERTICALITY_M).all(axis=-1) & (dz[..., None] >= dxy).all(axis=-1)
    vertical |= ~live
    last = np.where(~vertical, np.arange(p.shape[1])[None], -1).max(axis=1)  # last non-vertical segment
    rows = np.arange(len(p))
    first_run = last + 1
    count = keys.segments
    has_run = first_run < count
    run_start_z = start[rows, np.minimum(first_run, p.shape[1] - 1), 2]
    run_end_z = end[rows, np.maximum(count - 1, 0), 2]
    to_descend = run_start_z - (run_end_z + FIRMWARE_PREFERRED_DESCENT_M)
    t = keys.t_s
    landing = np.where(last >= 0, t[rows, last + 1], t[rows, 0])  # the end of the last non-vertical one
    run_start_t = t[rows, np.minimum(first_run, count)]
    in_run = (np.arange(p.shape[1])[None] >= first_run[:, None]) & live
    crossing = _first_crossing(keys.stage(), run_end_z + FIRMWARE_PREFERRED_DESCENT_M, in_run)
    crossing = np.where(np.isfinite(crossing), crossing, run_start_t)
    return np.where(has_run, np.where(to_descend > 0, crossing, run_start_t), landing)


# --- writing ---------------------------------------------------------------------------------


def _points(keys: FileKeypoints, drone: int, takeoff_s: float) -> list:
    """One drone's keypoints as written: [t, [x, y, z], controls], times after ``takeoff_s``."""
    n = int(keys.segments[drone])
    times = [round(x - takeoff_s, 3) + 0.0 for x in keys.t_s[drone, : n + 1].tolist()]
    ctrl = (to_nwu(keys.controls_m[drone, :n]) + 0.0).tolist()  # + 0.0: no "-0.0" in the file
    linear = keys.linear[drone].tolist()
    first = min(int(np.searchsorted(keys.t_s[drone, : n + 1], takeoff_s - 1e-9)), n - 1)
    out = [[times[first], ctrl[first][0], []]]
    for k in range(first, n):
        out.append([times[k + 1], ctrl[k][3], [] if linear[k] else [ctrl[k][1], ctrl[k][2]]])
    return out


def _r(p: np.ndarray) -> list[float]:
    return [round(float(v), 3) + 0.0 for v in p]


def _our_document(show: Show) -> dict:
    """show.json's parts other than the drones, for a show dls planned."""
    fence = show.geofence
    doc = {
        "version": 1,
        "environment": {"type": "outdoor"},
        "meta": {"title": show.name, "segments": _segments(show)},
        "settings": {
            "cues": {"version": 1, "items": [{"name": p.name, "time": round(p.start_s, 3)} for p in show.phases]},
            "validation": {
                "maxAltitude": fence.max_altitude_m if fence else None,
                "maxVelocityXY": show.limits.v_xy_mps,
                "maxVelocityZ": show.limits.v_z_mps,
                "maxAccelerationXY": show.limits.a_mps2,
                "maxAccelerationZ": show.limits.a_mps2,
                "minDistance": show.limits.min_separation_m,
            },
        },
        "swarm": {},
    }
    if show.frame is not None:
        f = show.frame
        doc["environment"]["location"] = {
            "origin": [round(f.origin_lat_deg * 1e7), round(f.origin_lon_deg * 1e7), round(f.origin_alt_m * 1e3)],
            "orientation": f.heading_deg,
        }
    return doc


def _fence_json(fence: Geofence) -> dict:
    return {
        "version": 1,
        "action": fence.action,
        "polygons": [
            {"isInclusion": bool(inc), "points": [_r(to_nwu(np.array([x, y, 0.0]))) for x, y in poly]}
            for poly, inc in zip(fence.polygons, fence.inclusion)
        ],
    }


def _kept(show: Show) -> dict:
    """What a Skybrush file held that dls keeps, if it still fits this show (a show file's
    ``source`` is read from disk: anything else is ignored, never written half)."""
    kept = (show.source or {}).get("skybrush")
    if not isinstance(kept, dict):
        return {}
    drones = kept.get("drones")
    usable = (
        isinstance(drones, list)
        and len(drones) == show.drones
        and all(
            isinstance(d, dict)
            and isinstance(d.get("settings"), dict)
            and isinstance(d["settings"].get("trajectory"), dict)
            and isinstance(d["settings"].get("lights", {}), dict)
            for d in drones
        )
    )
    out = {"fence": kept.get("fence", "given"), "drones": drones if usable else None}
    if usable and isinstance(kept.get("show"), dict) and isinstance(kept["show"].get("settings", {}), dict):
        out["show"] = kept["show"]
    return out


def write_skyc(show: Show) -> bytes:
    """The show as a compiled Skybrush show. A show read from a .skyc gets back what dls did not
    use (ids, cues, names, takeoff and landing times, unknown keys); keypoints are refitted on
    whole milliseconds and rounded within the show's limits (planner.keypoints)."""
    keys = fit(show.trajectory, show.limits)
    landing = firmware_landing_s(keys)
    kept = _kept(show)
    kept_drones = kept.get("drones")
    doc = copy.deepcopy(kept["show"]) if "show" in kept else _our_document(show)
    doc["version"] = 1  # what dls writes, whatever the source said
    if show.geofence is not None and kept.get("fence", "given") != "default":
        doc.setdefault("settings", {})["geofence"] = _fence_json(show.geofence)
    end = show.trajectory.evaluate(show.duration_s)
    drones = []
    for i in range(show.drones):
        if kept_drones:
            entry = copy.deepcopy(kept_drones[i])
        else:
            entry = {
                "type": "generic",
                "settings": {
                    "name": f"drone_{i + 1:04d}",
                    "home": _r(to_nwu(show.slots_m[i])),
                    "landAt": _r(to_nwu(end[i])),
                    "trajectory": {"version": 1, "takeoffTime": 0.0, "landingTime": round(float(landing[i]), 3)},
                    "lights": {"version": 1},
                },
            }
        settings = entry["settings"]
        trajectory = settings["trajectory"]
        takeoff = trajectory.get("takeoffTime", 0.0)
        if not (is_number(takeoff) and 0 <= takeoff < show.duration_s):
            takeoff = trajectory["takeoffTime"] = 0.0
        trajectory["points"] = _points(keys, i, float(takeoff))
        program = encode(show.lights.times_s, show.lights.colors_rgb[:, i])
        settings["lights"] = dict(settings.get("lights") or {"version": 1}, data=base64.b64encode(program).decode())
        drones.append(entry)
    doc["swarm"] = dict(doc["swarm"] if isinstance(doc.get("swarm"), dict) else {}, drones=drones)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("show.json", json.dumps(doc))
    return buf.getvalue()


def _segments(show: Show) -> dict:
    kinds = {p.kind: (p.start_s, p.end_s) for p in show.phases}
    out = {}
    if "takeoff" in kinds:
        out["takeoff"] = [0.0, round(kinds["takeoff"][1], 3)]
    if "landing" in kinds:
        out["landing"] = [round(kinds["landing"][0], 3), round(show.duration_s, 3)]
        out["show"] = [out.get("takeoff", [0, 0])[1], out["landing"][0]]
    return out


# --- CSV --------------------------------------------------------------------------------------


def write_csv(show: Show, rate_hz: float = 4.0) -> bytes:
    times = np.arange(0.0, show.duration_s + 1e-9, 1.0 / rate_hz)
    if times[-1] < show.duration_s - 1e-9:
        times = np.append(times, show.duration_s)
    pos = to_nwu(show.trajectory.sample(times))
    colors = np.stack([show.lights.evaluate(t) for t in times])
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for i in range(show.drones):
            text = io.StringIO()
            out = csv.writer(text)
            out.writerow(CSV_HEADER)
            for k, t in enumerate(times):
                p, c = pos[k, i], colors[k, i]
                out.writerow(
                    [int(round(t * 1000)), f"{p[0]:.3f}", f"{p[1]:.3f}", f"{p[2]:.3f}", int(c[0]), int(c[1]), int(c[2])]
                )
            z.writestr(f"Drone {i + 1}.csv", text.getvalue())
    return buf.getvalue()


def _csv_table(arc: _Archive, name: str) -> np.ndarray:
    """One drone's samples: rows of time [ms], x, y, z [m] (nwu), red, green, blue (0-255)."""
    text = arc.read(name).decode("utf-8-sig", errors="replace")
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise arc.fail(name, f"is not CSV text ({exc}); export the show again") from None
    if not rows or not rows[0] or not (rows[0][0].startswith("Time [msec]") or rows[0][0].startswith("Time_msec")):
        raise arc.fail(name, "does not start with the header Time [msec],x [m],y [m],z [m],Red,Green,Blue")
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        here = f"{name} line {line}"
        try:
            nums = [float(v) for v in row[:7]]
        except ValueError:
            raise arc.fail(here, "has a value that is not a number; give time, x, y, z, red, green, blue") from None
        if len(nums) < 4 or not all(math.isfinite(v) for v in nums):
            raise arc.fail(here, "needs finite time and x, y, z")
        if not 0 <= nums[0] <= budget.MAX_SHOW_S * 1000:
            raise arc.fail(here, f"time {nums[0]:g} ms is not within 0 to {budget.MAX_SHOW_S * 1000:g} ms")
        if max(abs(v) for v in nums[1:4]) > budget.MAX_COORD_M:
            raise arc.fail(here, f"a coordinate is more than {budget.MAX_COORD_M:g} m from the origin")
        if any(not 0 <= v <= 255 for v in nums[4:]):
            raise arc.fail(here, "has a colour outside 0-255; give red, green, blue as 0-255")
        if values and nums[0] <= values[-1][0]:
            raise arc.fail(here, f"time {nums[0]:g} ms does not come after {values[-1][0]:g} ms")
        values.append(nums + [255.0] * (7 - len(nums)))
    if not values:
        raise arc.fail(name, "has no samples")
    return np.array(values)


def _spline_pieces(t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A C2 cubic spline through the samples (natural ends): breaks (K,), cubics (K-1, 4, 3).

    The samples come from a smooth curve; straight lines between them would fly corners with
    unbounded acceleration and report none."""
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(t, p, axis=0, bc_type="natural")
    return t, spline.c[::-1].transpose(1, 0, 2)  # (pieces, power ascending, xyz)


def read_csv(data: bytes, source: str) -> Show:
    arc = _Archive(data, source)
    names = sorted(
        (n for n in arc.names if n.lower().endswith(".csv")),
        key=lambda n: [int(x) if x.isdigit() else x for x in re.split(r"(\d+)", n)],
    )
    if not names:
        raise arc.fail("archive", "holds no .csv file; a Skybrush CSV export has one CSV per drone")
    budget.check_drones(len(names), f"{source}: archive")
    tables = [_csv_table(arc, name) for name in names]
    longest = max(len(t) for t in tables)
    if longest * len(tables) > budget.MAX_PIECES:
        raise arc.fail(
            "archive",
            f"{len(tables)} drones with up to {longest} samples each is more than dls reads "
            f"({budget.MAX_PIECES} in all); export at a lower rate",
        )
    end = max(table[-1, 0] / 1000 for table in tables)
    per_drone, programs = [], []
    for table in tables:
        t = table[:, 0] / 1000
        p = from_nwu(table[:, 1:4])
        per_drone.append(_hold(p[0], 0.0, max(end, 1e-3)) if len(t) == 1 else _spline_pieces(t, p))
        programs.append((t, np.rint(table[:, 4:7]).astype(np.uint8)))
    breaks, coeffs = _pack(per_drone, max(end, 1e-3))
    stage = PolyStage("show", breaks, coeffs)
    homes = stage.evaluate(0.0)
    return _finish(
        Path(source).stem,
        None,  # a CSV export has no location: flying it needs --origin
        Limits(),
        stage,
        _merge_lights(programs, source),
        homes,
        (Phase("show", "show", 0.0, stage.duration_s),),
        None,
    )
