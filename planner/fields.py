"""Reading one table of a parsed document (a TOML spec table, a JSON object of a show file) with
every value's type and range checked, and every problem named by file, field and fix."""

from __future__ import annotations

import math
from dataclasses import fields as dataclass_fields
from typing import Any

from planner.colors import parse_rgb
from planner.errors import InputError


def read_toml(text: str, source: Any) -> dict:
    """A TOML document, or the one-line error naming the file and where its syntax breaks."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML ({exc}); fix the syntax at that line") from None


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class Fields:
    """One table being read; remembers which keys were used so that unknown ones can be flagged.

    ``syntax`` is how an example is written in the document: ``toml`` (key = 2.0) or ``json``
    ("key": 2.0).
    """

    def __init__(self, source: Any, where: str, data: Any, syntax: str = "toml") -> None:
        self.source, self.where, self.syntax = source, where, syntax
        if not isinstance(data, dict):
            raise InputError(
                f"{source}: {where} must be a table; write it as [{where}] with keys below it"
                if syntax == "toml"
                else f"{source}: {where} must be a JSON object, got {type(data).__name__}; the file is damaged"
            )
        self.data, self.used = data, set()

    def example(self, key: str, value: Any) -> str:
        return f"{key} = {value}" if self.syntax == "toml" else f'"{key}": {value}'

    def fail(self, key: str, problem: str, fix: str) -> InputError:
        return InputError(f"{self.source}: {self.where}.{key}: {problem}; {fix}")

    def get(self, key: str, default: Any = None, required: bool = False) -> Any:
        self.used.add(key)
        if key not in self.data or (self.syntax == "json" and self.data[key] is None and not required):
            if required:
                raise self.fail(key, "is missing", f"add {self.example(key, '...')} to {self.where.split('[')[0]}")
            return default
        return self.data[key]

    def table(self, key: str, required: bool = False) -> Fields:
        return Fields(self.source, f"{self.where}.{key}", self.get(key, {}, required), self.syntax)

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        required: bool = False,
        positive: bool = False,
        minimum: float | None = None,
        maximum: float | None = None,
        unit: str = "",
    ) -> float | None:
        value = self.get(key, default, required)
        if value is None:
            return None
        if not is_number(value):
            raise self.fail(
                key,
                f"must be a finite number{unit and ' of ' + unit}, got {value!r}",
                f"write e.g. {self.example(key, 2.0)}",
            )
        if positive and value <= 0:
            raise self.fail(key, f"must be positive, got {value}", f"give a value above 0{unit and ' ' + unit}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be at least {minimum:g}, got {value:g}", f"give {minimum:g} or more")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be at most {maximum:g}, got {value:g}", f"give {maximum:g} or less")
        return float(value)

    def record(self, cls: type, ranges: dict[str, tuple[float, float]], *, required: bool = False):
        """A frozen dataclass of numbers (``Limits``, ``Frame``) read field by field, each within its
        range; a missing field takes the dataclass's default unless ``required``."""
        base = cls()
        return cls(
            **{
                f.name: self.number(
                    f.name,
                    None if required else getattr(base, f.name),
                    required=required,
                    minimum=ranges[f.name][0],
                    maximum=ranges[f.name][1],
                )
                for f in dataclass_fields(cls)
            }
        )

    def integer(
        self,
        key: str,
        default: int | None = None,
        *,
        required: bool = False,
        minimum: int = 1,
        maximum: int | None = None,
    ) -> int | None:
        value = self.get(key, default, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(
                key, f"must be a whole number, got {value!r}", f"write e.g. {self.example(key, max(minimum, 16))}"
            )
        if value < minimum:
            raise self.fail(key, f"must be at least {minimum}, got {value}", f"give {minimum} or more")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be at most {maximum}, got {value}", f"give {maximum} or less")
        return value

    def text(
        self, key: str, default: str | None = None, *, required: bool = False, choices: tuple[str, ...] = ()
    ) -> str | None:
        value = self.get(key, default, required)
        if value is None:
            return None
        if not isinstance(value, str):
            example = f'"{choices[0] if choices else "..."}"'
            raise self.fail(
                key, f"must be a string, got {value!r}", f"write it in quotes, e.g. {self.example(key, example)}"
            )
        if choices and value not in choices:
            raise self.fail(key, f"{value!r} is not known", f"use one of {', '.join(choices)}")
        return value

    def vector(
        self, key: str, length: int, default: tuple | None = None, *, limit: float = math.inf
    ) -> tuple[float, ...] | None:
        """A list of ``length`` finite numbers, each at most ``limit`` in magnitude."""
        value = self.get(key, default)
        if value is None:
            return None
        example = f"[{', '.join(['0.0'] * length)}]"
        if not isinstance(value, (list, tuple)) or len(value) != length or not all(is_number(v) for v in value):
            raise self.fail(
                key,
                f"must be a list of {length} finite numbers, got {value!r}",
                f"write e.g. {self.example(key, example)}",
            )
        if any(abs(v) > limit for v in value):
            raise self.fail(key, f"{value!r} is beyond {limit:g} m", f"give values within ±{limit:g} m")
        return tuple(float(v) for v in value)

    def vectors(self, key: str, length: int, *, limit: float = math.inf, most: int = 1000) -> tuple[tuple, ...]:
        """A list of up to ``most`` lists of ``length`` finite numbers (waypoints); () if absent."""
        value = self.get(key, [])
        example = f"[[{', '.join(['0.0'] * length)}], [{', '.join(['1.0'] * length)}]]"
        ok = isinstance(value, (list, tuple)) and all(
            isinstance(v, (list, tuple)) and len(v) == length and all(is_number(x) for x in v) for v in value
        )
        if not ok:
            shown = repr(value) if len(repr(value)) < 60 else repr(value)[:57] + "..."
            raise self.fail(
                key,
                f"must be a list of lists of {length} finite numbers, got {shown}",
                f"write e.g. {self.example(key, example)}",
            )
        if len(value) > most:
            raise self.fail(key, f"has {len(value)} entries", f"give at most {most}")
        if any(abs(x) > limit for v in value for x in v):
            raise self.fail(key, f"has values beyond {limit:g} m", f"give values within ±{limit:g} m")
        return tuple(tuple(float(x) for x in v) for v in value)

    def tables(self, key: str, *, most: int = 1000) -> list[Fields]:
        """An array of tables (``[[where.key]]`` in TOML), each read as its own Fields; [] if absent."""
        value = self.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, "must be a list of tables", f"write each as [[{self.where.split('[')[0]}.{key}]]")
        if len(value) > most:
            raise self.fail(key, f"has {len(value)} entries", f"give at most {most}")
        return [Fields(self.source, f"{self.where}.{key}[{k + 1}]", v, self.syntax) for k, v in enumerate(value)]

    def color(self, key: str, default: str = "#ffffff") -> tuple[int, int, int]:
        value = self.get(key, default)
        rgb = parse_rgb(value)
        if rgb is None:
            example = self.example(key, '"#rrggbb"')
            raise self.fail(key, f"{value!r} is not a colour", f"give {example} or a name such as red")
        return rgb

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            known = ", ".join(sorted(self.used))
            raise self.fail(unknown[0], "is not a known key", f"remove it or use one of: {known}")
