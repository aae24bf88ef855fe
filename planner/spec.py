"""Show specifications (``configs/shows/*.toml``): parsed, validated, frozen.

Every problem is reported as one line naming the file, the key and the fix.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from matplotlib.colors import to_rgb

from planner.choices import DEFAULT_FILL, KINDS, PIXEL_SELECTIONS, PLANES
from planner.errors import InputError
from planner.formation import FormationSpec
from planner.frame import Frame
from planner.limits import Limits
from planner.placement import Placement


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


# --- validation helpers ----------------------------------------------------------------------


class _Table:
    """One TOML table being read; remembers which keys were used to flag unknown ones."""

    def __init__(self, path: Path, where: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise InputError(f"{path}: [{where}] must be a table; write it as [{where}] with keys below it")
        self.path, self.where, self.data, self.used = path, where, data, set()

    def fail(self, key: str, problem: str, fix: str) -> InputError:
        return InputError(f"{self.path}: {self.where}.{key}: {problem}; {fix}")

    def get(self, key: str, default: Any = None, required: bool = False) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise self.fail(key, "is missing", f"add {key} = ... to [{self.where.split('[')[0]}]")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        required: bool = False,
        positive: bool = False,
        minimum: float | None = None,
        unit: str = "",
    ) -> float | None:
        value = self.get(key, default, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(
                key, f"must be a finite number{unit and ' of ' + unit}, got {value!r}", f"write e.g. {key} = 2.0"
            )
        if positive and value <= 0:
            raise self.fail(key, f"must be positive, got {value}", f"give a value above 0{unit and ' ' + unit}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be at least {minimum:g}, got {value}", f"give {minimum:g} or more")
        return float(value)

    def integer(self, key: str, default: int | None = None, *, required: bool = False, minimum: int = 1) -> int | None:
        value = self.get(key, default, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"must be a whole number, got {value!r}", f"write e.g. {key} = {max(minimum, 16)}")
        if value < minimum:
            raise self.fail(key, f"must be at least {minimum}, got {value}", f"give {minimum} or more")
        return value

    def text(
        self, key: str, default: str | None = None, *, required: bool = False, choices: tuple[str, ...] = ()
    ) -> str | None:
        value = self.get(key, default, required)
        if value is None:
            return None
        if not isinstance(value, str):
            raise self.fail(
                key,
                f"must be a string, got {value!r}",
                f'write it in quotes, e.g. {key} = "{choices[0] if choices else "..."}"',
            )
        if choices and value not in choices:
            raise self.fail(key, f"{value!r} is not known", f"use one of {', '.join(choices)}")
        return value

    def vector(self, key: str, length: int, default: tuple | None = None) -> tuple[float, ...] | None:
        value = self.get(key, default)
        if value is None:
            return None
        if (
            not isinstance(value, (list, tuple))
            or len(value) != length
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        ):
            example = ", ".join(["0.0"] * length)
            raise self.fail(
                key, f"must be a list of {length} finite numbers, got {value!r}", f"write e.g. {key} = [{example}]"
            )
        return tuple(float(v) for v in value)

    def color(self, key: str, default: str = "#ffffff") -> tuple[int, int, int]:
        value = self.get(key, default)
        try:
            return tuple(int(round(255 * c)) for c in to_rgb(value))  # type: ignore[return-value]
        except (ValueError, TypeError):
            raise self.fail(
                key, f"{value!r} is not a colour", 'give "#rrggbb" or a colour name such as "red"'
            ) from None

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            known = ", ".join(sorted(self.used))
            raise self.fail(unknown[0], "is not a known key", f"remove it or use one of: {known}")


# --- the spec --------------------------------------------------------------------------------

_SOURCE_KEY = {"text": "text", "shape": "shape", "picture": "file", "svg": "file", "points": "file"}


def _formation(t: _Table, index: int, fleet: Fleet, limits: Limits, seed: int) -> Step:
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
    spacing = t.number("spacing_m", positive=True, unit="metres")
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
    size = t.number("size_m", None if kind == "points" else 10.0, positive=True, unit="metres")
    placement = Placement(
        size_m=size,
        center_m=t.vector("center_m", 3),
        plane=t.text("plane", "vertical", choices=PLANES),
        yaw_deg=t.number("yaw_deg", 0.0),
        pitch_deg=t.number("pitch_deg", 0.0),
        roll_deg=t.number("roll_deg", 0.0),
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
        threshold=t.number("threshold", minimum=0.0),
        color_rgb=t.color("color"),
        min_spacing_m=t.number("min_spacing_m", limits.min_separation_m, positive=True, unit="metres"),
        seed=t.integer("seed", seed + index, minimum=0),
    )
    hold = t.number("hold_s", 2.0, minimum=0.0, unit="seconds")
    t.done()
    return Step(spec, hold)


def parse_spec(text: str, path: Path) -> ShowSpec:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc}); fix the syntax at that line") from None
    top = _Table(path, "spec", data)
    show = _Table(path, "show", top.get("show", {}))
    name = show.text("name", path.stem)
    description = show.text("description", "")
    seed = show.integer("seed", 0, minimum=0)
    show.done()

    ft = _Table(path, "fleet", top.get("fleet", required=True))
    fleet = Fleet(
        drones=ft.integer("drones", required=True),
        grid_spacing_m=ft.number("grid_spacing_m", 2.0, positive=True, unit="metres"),
        grid_columns=ft.integer("grid_columns"),
        grid_center_m=ft.vector("grid_center_m", 2, (0.0, 0.0)),
        takeoff_altitude_m=ft.number("takeoff_altitude_m", 6.0, positive=True, unit="metres"),
    )
    ft.done()

    lt = _Table(path, "limits", top.get("limits", {}))
    defaults = Limits()
    limits = Limits(**{f.name: lt.number(f.name, getattr(defaults, f.name), positive=True) for f in fields(Limits)})
    if limits.downwash_ratio < 1:
        raise lt.fail(
            "downwash_ratio",
            f"must be at least 1 (the keep-out is taller than wide), got {limits.downwash_ratio:g}",
            "use 1 for a sphere or e.g. 2",
        )
    if fleet.grid_spacing_m < limits.min_separation_m:
        raise ft.fail(
            "grid_spacing_m",
            f"{fleet.grid_spacing_m:g} m is below the separation {limits.min_separation_m:g} m",
            f"space the ground slots at least {limits.min_separation_m:g} m apart",
        )
    lt.done()

    frt = _Table(path, "frame", top.get("frame", {}))
    base = Frame()
    frame = Frame(
        origin_lat_deg=frt.number("origin_lat_deg", base.origin_lat_deg),
        origin_lon_deg=frt.number("origin_lon_deg", base.origin_lon_deg),
        origin_alt_m=frt.number("origin_alt_m", base.origin_alt_m),
        heading_deg=frt.number("heading_deg", base.heading_deg),
    )
    if not -90 <= frame.origin_lat_deg <= 90 or not -180 <= frame.origin_lon_deg <= 180:
        raise frt.fail(
            "origin_lat_deg",
            "is not a position on Earth",
            "give latitude in -90..90 and longitude in -180..180 degrees",
        )
    frt.done()

    raw = top.get("formation", required=True)
    if not isinstance(raw, list) or not raw:
        raise top.fail(
            "formation", "must be one or more [[formation]] tables", "add at least one [[formation]] section"
        )
    steps = tuple(
        _formation(_Table(path, f"formation[{i + 1}]", item), i, fleet, limits, seed) for i, item in enumerate(raw)
    )
    top.done()
    return ShowSpec(
        name=name, fleet=fleet, limits=limits, frame=frame, steps=steps, path=path, description=description, seed=seed
    )


def load_spec(path: Path) -> ShowSpec:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(
            f"{path}: file not found; give the path of a show spec such as configs/shows/numbers.toml"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({type(exc).__name__}); give a readable TOML file") from None
    return parse_spec(text, path)
