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
from dataclasses import asdict, fields

import numpy as np

from planner.errors import InputError
from planner.frame import Frame
from planner.geofence import Geofence
from planner.kinematics import limits_report
from planner.lights import LightProgram
from planner.limits import Limits
from planner.separation import certify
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
        "frame": asdict(show.frame),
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


class _Reader:
    def __init__(self, data: bytes, source: str) -> None:
        self.source = source
        try:
            self.zip = zipfile.ZipFile(io.BytesIO(data))
            self.names = set(self.zip.namelist())
        except zipfile.BadZipFile:
            raise InputError(
                f"{source}: not a dls show file (not a ZIP archive); give a file written by dls plan"
            ) from None

    def fail(self, where: str, problem: str) -> InputError:
        return InputError(f"{self.source}: {where}: {problem}")

    def array(self, name: str, shape_tail: tuple[int, ...] = (), dtype=float) -> np.ndarray:
        member = f"{name}.npy"
        if member not in self.names:
            raise self.fail(member, "is missing; the file is incomplete, write it again with dls plan")
        try:
            arr = np.load(io.BytesIO(self.zip.read(member)), allow_pickle=False)
        except (ValueError, OSError, zipfile.BadZipFile) as exc:
            raise self.fail(member, f"cannot be read ({type(exc).__name__}); the file is damaged") from None
        if arr.shape[arr.ndim - len(shape_tail) :] != shape_tail and shape_tail:
            raise self.fail(member, f"has shape {arr.shape}, expected (..., {', '.join(map(str, shape_tail))})")
        if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
            raise self.fail(member, "holds NaN or infinite numbers; the file is damaged")
        return arr.astype(dtype, copy=False)


def loads(data: bytes, source: str = "show") -> Show:
    r = _Reader(data, source)
    if "meta.json" not in r.names:
        raise r.fail("meta.json", "is missing; this is not a dls show file")
    try:
        meta = json.loads(r.zip.read("meta.json"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise r.fail("meta.json", "is not valid JSON; the file is damaged") from None
    if meta.get("format") != FORMAT:
        raise r.fail("meta.json format", f"is {meta.get('format')!r}, not {FORMAT!r}; give a file written by dls plan")
    version = meta.get("version")
    if not isinstance(version, int) or version > VERSION or version < 1:
        raise r.fail(
            "meta.json version",
            f"{version!r} is not supported (this dls reads version {VERSION}); upgrade dls or re-plan the show",
        )
    try:
        limits = Limits(**{f.name: float(meta["limits"][f.name]) for f in fields(Limits)})
        frame = Frame(**{f.name: float(meta["frame"][f.name]) for f in fields(Frame)})
        phases = tuple(
            Phase(str(p["name"]), str(p["kind"]), float(p["start_s"]), float(p["end_s"])) for p in meta["phases"]
        )
        stage_meta = list(meta["stages"])
    except (KeyError, TypeError, ValueError) as exc:
        raise r.fail("meta.json", f"lacks or mangles {exc}; the file is damaged") from None
    slots = r.array("slots_m", (3,))
    n = len(slots)
    if n == 0:
        raise r.fail("slots_m", "is empty: a show needs at least one drone")
    stages = []
    for k, sm in enumerate(stage_meta):
        where = f"stage {k + 1} ({sm.get('name', '?')})"
        if sm.get("kind") == "line":
            start, delta = r.array(f"stage{k}_start_m", (3,)), r.array(f"stage{k}_delta_m", (3,))
            breaks, coeffs = r.array(f"stage{k}_breaks_s"), r.array(f"stage{k}_coeffs", (4,))
            if len(start) != n or len(delta) != n:
                raise r.fail(where, f"has {len(start)} drones, the show has {n}")
            if breaks.ndim != 1 or len(breaks) != len(coeffs) + 1 or breaks[0] != 0 or np.any(np.diff(breaks) < 0):
                raise r.fail(where, "has times that are not increasing from 0; the file is damaged")
            stages.append(LineStage(str(sm["name"]), start, delta, Profile(breaks, coeffs)))
        elif sm.get("kind") == "poly":
            breaks, coeffs = r.array(f"stage{k}_breaks_s"), r.array(f"stage{k}_coeffs", (4, 3))
            if breaks.ndim != 2 or coeffs.ndim != 4 or len(breaks) != n or breaks.shape[1] != coeffs.shape[1] + 1:
                raise r.fail(where, "has per-drone pieces that do not match the drones; the file is damaged")
            if np.any(np.diff(breaks, axis=1) < 0) or np.any(breaks[:, 0] != 0):
                raise r.fail(where, "has times that are not increasing from 0; the file is damaged")
            stages.append(PolyStage(str(sm["name"]), breaks, coeffs))
        elif sm.get("kind") == "hold":
            pos = r.array(f"stage{k}_pos_m", (3,))
            duration = float(sm.get("duration_s", -1))
            if len(pos) != n or not np.isfinite(duration) or duration < 0:
                raise r.fail(where, "has the wrong number of drones or a negative duration")
            stages.append(HoldStage(str(sm["name"]), pos, duration))
        else:
            raise r.fail(where, f"has unknown kind {sm.get('kind')!r}")
    if not stages:
        raise r.fail("meta.json stages", "is empty: a show needs at least one stage")
    times, colors = r.array("light_times_s"), r.array("light_colors_rgb", (3,), dtype=np.uint8)
    if times.ndim != 1 or np.any(np.diff(times) < 0) or colors.shape[:2] != (len(times), n):
        raise r.fail("light_times_s", "LED keyframes are out of order or do not match the drones")
    trajectory = Trajectory(tuple(stages))
    fence = None
    if meta.get("geofence"):
        try:
            g = meta["geofence"]
            polygons = tuple(np.asarray(p, dtype=float).reshape(-1, 2) for p in g["polygons"])
            fence = Geofence(
                polygons,
                tuple(bool(x) for x in g["inclusion"]),
                float(g["max_altitude_m"]),
                str(g.get("action", "land")),
            )
        except (KeyError, TypeError, ValueError):
            raise r.fail("meta.json geofence", "is malformed; the file is damaged") from None
    separation = certify(trajectory, limits.min_separation_m, limits.downwash_ratio)
    return Show(
        str(meta.get("name", "show")),
        trajectory,
        LightProgram(times, colors),
        slots,
        limits,
        frame,
        phases,
        separation,
        limits_report(trajectory),
        tuple(meta.get("repaired", [])),
        fence,
    )
