"""Show specifications (``configs/shows/*.toml``): parsed, validated, frozen.

Every problem is reported as one line naming the file, the key and the fix.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from planner import budget
from planner.choices import DEFAULT_FILL, KINDS, PIXEL_SELECTIONS, PLANES
from planner.errors import InputError
from planner.fields import Fields, read_toml
from planner.formation import FormationSpec
from planner.frame import RANGES as FRAME_RANGES
from planner.frame import Frame
from planner.light_motion import AXES as WAVE_AXES
from planner.light_motion import LightWave
from planner.limits import RANGES as LIMIT_RANGES
from planner.limits import Limits
from planner.motion import AXES, MAX_WAYPOINTS, Keyframe, Motion
from planner.placement import Placement

#: Formations in one show; more is a generated file gone wrong (each costs a transition to plan).
MAX_FORMATIONS = 200


@dataclass(frozen=True)
class Fleet:
    drones: int
    grid_spacing_m: float = 2.0
    grid_columns: int | None = None
    grid_center_m: tuple[float, float] = (0.0, 0.0)
    #: Altitude of the staging layer above the grid, where drones climb to and spares wait dark.
    takeoff_altitude_m: float = 6.0


@dataclass(frozen=True)
class Step:
    formation: FormationSpec
    hold_s: float = 2.0
    motion: Motion | None = None  # how the formation moves during its hold (planner.motion)
    wave: LightWave | None = None  # a light wave through it during its hold (planner.light_motion)


@dataclass(frozen=True)
class ShowSpec:
    name: str
    fleet: Fleet
    limits: Limits
    frame: Frame
    steps: tuple[Step, ...]
    path: Path
    description: str = ""
    seed: int = 0

    @property
    def base_dir(self) -> Path:
        return self.path.parent


# --- the spec --------------------------------------------------------------------------------

_SOURCE_KEY = {"text": "text", "shape": "shape", "picture": "file", "svg": "file", "points": "file"}


def _keyframe(k: Fields) -> Keyframe:
    frame = Keyframe(
        t_s=k.number("t_s", required=True, positive=True, maximum=budget.MAX_SHOW_S, unit="seconds"),
        scale=k.number("scale", 1.0, minimum=0.1, maximum=10.0),
        rotate_deg=k.number("rotate_deg", 0.0, minimum=-3600.0, maximum=3600.0, unit="degrees"),
        offset_m=k.vector("offset_m", 3, (0.0, 0.0, 0.0), limit=budget.MAX_COORD_M),
    )
    k.done()
    return frame


def _formation(t: Fields, index: int, fleet: Fleet, limits: Limits, seed: int) -> Step:
    kind = t.text("kind", required=True, choices=KINDS)
    if kind == "mesh":
        model, file = t.text("model"), t.text("file")
        if (model is None) == (file is None):
            raise t.fail(
                "model",
                "a mesh formation needs exactly one of model or file",
                'give model = "car" (built-in) or file = "model.obj"',
            )
        source = model or file
    else:
        source = t.text(_SOURCE_KEY[kind], required=True)
    count = t.integer("drones")
    spacing = t.number("spacing_m", positive=True, maximum=budget.MAX_SIZE_M, unit="metres")
    if count is not None and spacing is not None:
        raise t.fail("spacing_m", "cannot be given together with drones", "give either drones = N or spacing_m = D")
    if count is None and spacing is None and kind != "points":
        count = fleet.drones
    if count is not None and count > fleet.drones:
        raise t.fail(
            "drones",
            f"{count} is more than the fleet's {fleet.drones} drones",
            f"use at most {fleet.drones} or raise fleet.drones",
        )
    size = t.number(
        "size_m", None if kind == "points" else 10.0, positive=True, maximum=budget.MAX_SIZE_M, unit="metres"
    )
    placement = Placement(
        size_m=size,
        center_m=t.vector("center_m", 3, limit=budget.MAX_COORD_M),
        plane=t.text("plane", "vertical", choices=PLANES),
        yaw_deg=t.number("yaw_deg", 0.0, minimum=-360.0, maximum=360.0),
        pitch_deg=t.number("pitch_deg", 0.0, minimum=-360.0, maximum=360.0),
        roll_deg=t.number("roll_deg", 0.0, minimum=-360.0, maximum=360.0),
    )
    fills = ("surface", "volume") if kind == "mesh" else ("fill", "outline")
    spec = FormationSpec(
        kind=kind,
        source=source,
        name=t.text("name", f"formation {index + 1}"),
        count=count,
        spacing_m=spacing,
        placement=placement,
        fill=t.text("fill", DEFAULT_FILL[kind], choices=fills),
        font=t.text("font"),
        pixels=t.text("pixels", "foreground", choices=PIXEL_SELECTIONS),
        threshold=t.number("threshold", minimum=0.0, maximum=1.0),
        color_rgb=t.color("color"),
        min_spacing_m=t.number(
            "min_spacing_m", limits.min_separation_m, minimum=budget.MIN_SEPARATION_M, maximum=50.0, unit="metres"
        ),
        seed=t.integer("seed", seed + index, minimum=0),
    )
    hold = t.number("hold_s", 2.0, minimum=0.0, maximum=budget.MAX_SHOW_S, unit="seconds")
    motion = None
    if t.get("motion") is not None:
        m = t.table("motion")
        path = m.vectors("path_m", 3, limit=budget.MAX_COORD_M, most=MAX_WAYPOINTS)
        pulse = m.number("pulse", 0.0, minimum=0.0, maximum=1.0)
        keyframes = tuple(_keyframe(k) for k in m.tables("keyframes", most=MAX_WAYPOINTS))
        other = bool(path) or pulse > 0 or bool(keyframes)
        motion = Motion(
            rotate_deg_per_s=m.number(
                "rotate_deg_per_s", 0.0 if other else None, minimum=-360.0, maximum=360.0, required=not other
            ),
            axis=m.text("axis", "z", choices=tuple(AXES)),
            path_m=path,
            pulse=pulse,
            pulses=m.integer("pulses", 1, minimum=1, maximum=100),
            keyframes=keyframes,
        )
        kinds = {"path_m": path, "rotate_deg_per_s": motion.rotate_deg_per_s, "pulse": pulse, "keyframes": keyframes}
        given = [k for k, on in kinds.items() if on]
        if len(given) > 1:
            raise m.fail(given[0], f"and {given[1]} are both given", "a formation moves one way: keep one")
        times = [f.t_s for f in keyframes]
        if times and (any(b <= a for a, b in zip(times, times[1:])) or times[-1] > hold):
            raise m.fail(
                "keyframes", "must come in time order and by the formation's hold_s", f"give t_s within (0, {hold:g}]"
            )
        m.done()
    wave = None
    if t.get("lights") is not None:
        w = t.table("lights")
        wave = LightWave(
            color_rgb=w.color("wave_color", "#ffffff"),
            axis=w.text("wave_axis", "x", choices=tuple(WAVE_AXES)),
            wavelength_m=w.number("wavelength_m", 10.0, minimum=0.5, maximum=1000.0, unit="metres"),
            period_s=w.number("period_s", 2.0, minimum=0.2, maximum=600.0, unit="seconds"),
        )
        w.done()
    t.done()
    return Step(spec, hold, motion, wave)


def parse_spec(text: str, path: Path) -> ShowSpec:
    data = read_toml(text, path)
    top = Fields(path, "spec", data)
    show = Fields(path, "show", top.get("show", {}))
    name = show.text("name", path.stem)
    description = show.text("description", "")
    seed = show.integer("seed", 0, minimum=0)
    show.done()

    if "fleet" not in data:
        raise InputError(f"{path}: [fleet] is missing; add a [fleet] table with drones = N")
    ft = Fields(path, "fleet", top.get("fleet"))
    fleet = Fleet(
        drones=ft.integer("drones", required=True, maximum=budget.MAX_DRONES),
        grid_spacing_m=ft.number("grid_spacing_m", 2.0, positive=True, maximum=100.0, unit="metres"),
        grid_columns=ft.integer("grid_columns", maximum=budget.MAX_DRONES),
        grid_center_m=ft.vector("grid_center_m", 2, (0.0, 0.0), limit=budget.MAX_COORD_M),
        takeoff_altitude_m=ft.number("takeoff_altitude_m", 6.0, positive=True, maximum=500.0, unit="metres"),
    )
    ft.done()

    lt = Fields(path, "limits", top.get("limits", {}))
    limits = lt.record(Limits, LIMIT_RANGES)
    if fleet.grid_spacing_m < limits.min_separation_m:
        raise ft.fail(
            "grid_spacing_m",
            f"{fleet.grid_spacing_m:g} m is below the separation {limits.min_separation_m:g} m",
            f"space the ground slots at least {limits.min_separation_m:g} m apart",
        )
    lt.done()

    frt = Fields(path, "frame", top.get("frame", {}))
    frame = frt.record(Frame, FRAME_RANGES)
    frt.done()

    raw = top.get("formation")
    if not isinstance(raw, list) or not raw:
        raise top.fail(
            "formation", "must be one or more [[formation]] tables", "add at least one [[formation]] section"
        )
    if len(raw) > MAX_FORMATIONS:
        raise top.fail("formation", f"has {len(raw)} formations", f"give at most {MAX_FORMATIONS} in one show")
    steps = tuple(
        _formation(Fields(path, f"formation[{i + 1}]", item), i, fleet, limits, seed) for i, item in enumerate(raw)
    )
    top.done()
    return ShowSpec(
        name=name, fleet=fleet, limits=limits, frame=frame, steps=steps, path=path, description=description, seed=seed
    )


def load_spec(path: Path) -> ShowSpec:
    from planner.readers import read_bytes

    path = Path(path)
    data = read_bytes(path, "a show spec such as configs/shows/numbers.toml", limit=4 * 2**20)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: is not UTF-8 text; give a TOML show spec") from None
    return parse_spec(text, path)
