"""Our show file: one versioned ZIP holding everything needed to fly and to audit a show.

``meta.json`` has the format name and version, the limits, frame, phases and stage list, and the
certificate summary; the arrays (slots, each stage's geometry and s(t) profile, the LED
keyframes) are ``.npy`` members. ``dumps``/``loads`` work on bytes so the planner stays free of
file handling; the command line reads and writes the files.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import asdict

import numpy as np

from planner import budget
from planner.archive import Archive
from planner.fields import Fields
from planner.frame import RANGES as FRAME_RANGES
from planner.frame import Frame
from planner.geofence import FENCE_ACTIONS, Geofence
from planner.kinematics import limits_report
from planner.lights import LightProgram
from planner.limits import RANGES as LIMIT_RANGES
from planner.limits import Limits
from planner.separation import SeparationReport, certify
from planner.show import Phase, Show
from planner.timing import Profile
from planner.trajectory import HoldStage, LineStage, PolyStage, Trajectory

FORMAT = "dls-show"
VERSION = 1


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


def dumps(show: Show) -> bytes:
    arrays: dict[str, np.ndarray] = {
        "slots_m": show.slots_m,
        "light_times_s": show.lights.times_s,
        "light_colors_rgb": show.lights.colors_rgb,
    }
    stages = []
    for k, st in enumerate(show.trajectory.stages):
        if isinstance(st, LineStage):
            stages.append({"kind": "line", "name": st.name, "duration_s": st.duration_s})
            arrays[f"stage{k}_start_m"], arrays[f"stage{k}_delta_m"] = st.start_m, st.delta_m
            arrays[f"stage{k}_breaks_s"], arrays[f"stage{k}_coeffs"] = st.profile.breaks_s, st.profile.coeffs
        elif isinstance(st, PolyStage):
            stages.append({"kind": "poly", "name": st.name, "duration_s": st.duration_s})
            arrays[f"stage{k}_breaks_s"], arrays[f"stage{k}_coeffs"] = st.breaks_s, st.coeffs
        else:
            stages.append({"kind": "hold", "name": st.name, "duration_s": st.duration_s})
            arrays[f"stage{k}_pos_m"] = st.pos_m
    sep = show.separation
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "name": show.name,
        "drones": show.drones,
        "duration_s": show.duration_s,
        "frame": None if show.frame is None else asdict(show.frame),
        "source": show.source,
        "limits": asdict(show.limits),
        "phases": [asdict(p) for p in show.phases],
        "stages": stages,
        "repaired": list(show.repaired),
        "geofence": None
        if show.geofence is None
        else {
            "polygons": [p.tolist() for p in show.geofence.polygons],
            "inclusion": list(show.geofence.inclusion),
            "max_altitude_m": show.geofence.max_altitude_m,
            "action": show.geofence.action,
        },
        "certificate": {
            "min_separation_m": sep.min_distance_m,
            "min_separation_pair": list(sep.pair),
            "min_separation_time_s": sep.time_s,
            "violations": int(len(sep.violations)),
            **show.kinematics.maxima(),
        },
    }
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("meta.json", json.dumps(meta, indent=1))
        for name, array in arrays.items():
            z.writestr(f"{name}.npy", _npy(array))
    return buf.getvalue()


class _Reader(Archive):
    def __init__(self, data: bytes, source: str) -> None:
        super().__init__(data, source, "a show file written by dls plan")

    def array(self, name: str, shape_tail: tuple[int, ...] = (), dtype=float) -> np.ndarray:
        member = f"{name}.npy"
        if member not in self.names:
            raise self.fail(member, "is missing; the file is incomplete, write it again with dls plan")
        try:
            arr = np.load(io.BytesIO(self.read(member)), allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise self.fail(member, f"cannot be read ({type(exc).__name__}); the file is damaged") from None
        if arr.dtype.kind not in "biuf":
            raise self.fail(member, f"holds {arr.dtype} values, not numbers; the file is damaged")
        if arr.shape[arr.ndim - len(shape_tail) :] != shape_tail and shape_tail:
            raise self.fail(member, f"has shape {arr.shape}, expected (..., {', '.join(map(str, shape_tail))})")
        if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
            raise self.fail(member, "holds NaN or infinite numbers; the file is damaged")
        if dtype is np.uint8 and arr.size and (arr.min() < 0 or arr.max() > 255):
            raise self.fail(member, "holds colours outside 0-255; the file is damaged")
        return arr.astype(dtype, copy=False)


def _items(meta: Fields, key: str) -> list[Fields]:
    value = meta.get(key, [])
    if not isinstance(value, list):
        raise meta.fail(key, f"must be a list, got {type(value).__name__}", "the file is damaged; write it again")
    return [Fields(meta.source, f"{meta.where}.{key}[{k}]", v, "json") for k, v in enumerate(value)]


def _phase(t: Fields) -> Phase:
    start = t.number("start_s", required=True, minimum=0.0, maximum=budget.MAX_SHOW_S)
    end = t.number("end_s", required=True, minimum=start, maximum=budget.MAX_SHOW_S)
    return Phase(t.text("name", required=True), t.text("kind", required=True), start, end)


def loads(data: bytes, source: str = "show", separation: SeparationReport | None = None) -> Show:
    """The show a file holds, checked field by field; ``separation``: a certificate already made
    for this very show (when validating what we are about to write), else it is certified anew."""
    r = _Reader(data, source)
    if "meta.json" not in r.names:
        raise r.fail("meta.json", "is missing; this is not a dls show file")
    try:
        meta = Fields(source, "meta.json", json.loads(r.read("meta.json")), "json")
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
        raise r.fail("meta.json", "is not valid JSON; the file is damaged") from None
    if meta.get("format") != FORMAT:
        raise r.fail("meta.json format", f"is {meta.get('format')!r}, not {FORMAT!r}; give a file written by dls plan")
    version = meta.get("version")
    if not isinstance(version, int) or version > VERSION or version < 1:
        raise r.fail(
            "meta.json version",
            f"{version!r} is not supported (this dls reads version {VERSION}); upgrade dls or re-plan the show",
        )
    limits = meta.table("limits", required=True).record(Limits, LIMIT_RANGES)
    frame = None if meta.get("frame") is None else meta.table("frame").record(Frame, FRAME_RANGES, required=True)
    kept = meta.get("source")
    if kept is not None and not isinstance(kept, dict):
        raise r.fail("meta.json source", f"must be an object, got {type(kept).__name__}; the file is damaged")
    phases = tuple(_phase(t) for t in _items(meta, "phases"))
    stage_meta = _items(meta, "stages")
    name = meta.text("name", "show")
    repaired = tuple(t for t in meta.get("repaired", []) if isinstance(t, str))
    slots = r.array("slots_m", (3,))
    n = len(slots)
    if n == 0:
        raise r.fail("slots_m", "is empty: a show needs at least one drone")
    budget.check_drones(n, f"{source}: slots_m")
    stages = []
    for k, sm in enumerate(stage_meta):
        kind = sm.text("kind", required=True)
        stage_name = sm.text("name", required=True)
        duration = sm.number("duration_s", required=True, minimum=0.0, maximum=budget.MAX_SHOW_S)
        where = f"stage {k + 1} ({stage_name})"
        if kind == "line":
            start, delta = r.array(f"stage{k}_start_m", (3,)), r.array(f"stage{k}_delta_m", (3,))
            breaks, coeffs = r.array(f"stage{k}_breaks_s"), r.array(f"stage{k}_coeffs", (4,))
            if len(start) != n or len(delta) != n:
                raise r.fail(where, f"has {len(start)} drones, the show has {n}")
            if breaks.ndim != 1 or len(breaks) != len(coeffs) + 1 or breaks[0] != 0 or np.any(np.diff(breaks) < 0):
                raise r.fail(where, "has times that are not increasing from 0; the file is damaged")
            stages.append(LineStage(stage_name, start, delta, Profile(breaks, coeffs)))
        elif kind == "poly":
            breaks, coeffs = r.array(f"stage{k}_breaks_s"), r.array(f"stage{k}_coeffs", (4, 3))
            if breaks.ndim != 2 or coeffs.ndim != 4 or len(breaks) != n or breaks.shape[1] != coeffs.shape[1] + 1:
                raise r.fail(where, "has per-drone pieces that do not match the drones; the file is damaged")
            if np.any(np.diff(breaks, axis=1) < 0) or np.any(breaks[:, 0] != 0):
                raise r.fail(where, "has times that are not increasing from 0; the file is damaged")
            stages.append(PolyStage(stage_name, breaks, coeffs))
        elif kind == "hold":
            pos = r.array(f"stage{k}_pos_m", (3,))
            if len(pos) != n:
                raise r.fail(where, f"has {len(pos)} drones, the show has {n}")
            stages.append(HoldStage(stage_name, pos, duration))
        else:
            raise r.fail(where, f"has unknown kind {kind!r}; the file is damaged")
        if abs(stages[-1].duration_s - duration) > 1e-6 * max(1.0, duration):
            raise r.fail(
                where, f"lasts {stages[-1].duration_s:g} s but meta.json says {duration:g} s; the file is damaged"
            )
    if not stages:
        raise r.fail("meta.json stages", "is empty: a show needs at least one stage")
    times, colors = r.array("light_times_s"), r.array("light_colors_rgb", (3,), dtype=np.uint8)
    if times.ndim != 1 or np.any(np.diff(times) < 0) or colors.shape[:2] != (len(times), n):
        raise r.fail("light_times_s", "LED keyframes are out of order or do not match the drones")
    if len(times) and times[0] < 0:
        raise r.fail("light_times_s", "has a keyframe before the show starts; the file is damaged")
    trajectory = Trajectory(tuple(stages))
    budget.check_duration(trajectory.duration_s, f"{source}: stages", "the file is damaged; plan it again")
    fence = _geofence(meta) if meta.get("geofence") else None
    if separation is None:
        separation = certify(trajectory, limits.min_separation_m, limits.downwash_ratio)
    return Show(
        name,
        trajectory,
        LightProgram(times, colors),
        slots,
        limits,
        frame,
        phases,
        separation,
        limits_report(trajectory),
        repaired,
        fence,
        kept,
    )


def _geofence(meta: Fields) -> Geofence:
    g = meta.table("geofence")
    polygons = []
    listed = g.get("polygons", required=True)
    if not isinstance(listed, list):
        raise g.fail("polygons", f"must be a list of polygons, got {type(listed).__name__}", "the file is damaged")
    for k, p in enumerate(listed):
        try:
            poly = np.asarray(p, dtype=float).reshape(-1, 2)
        except (TypeError, ValueError):
            poly = np.zeros((0, 2))
        if len(poly) < 3 or not np.isfinite(poly).all() or np.abs(poly).max() > budget.MAX_COORD_M * 4:
            raise g.fail(f"polygons[{k}]", "is not a list of 3 or more finite [x, y] points", "the file is damaged")
        polygons.append(poly)
    inclusion = g.get("inclusion", required=True)
    if (
        not isinstance(inclusion, list)
        or len(inclusion) != len(polygons)
        or not all(isinstance(x, bool) for x in inclusion)
    ):
        raise g.fail("inclusion", "must be one true/false per polygon", "the file is damaged")
    top = g.number("max_altitude_m", required=True, positive=True, maximum=10000.0)
    action = g.text("action", "land", choices=FENCE_ACTIONS)
    return Geofence(tuple(polygons), tuple(inclusion), top, action)
