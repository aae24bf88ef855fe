"""Text to polygons: glyph outlines from any TrueType/OpenType font (read with fontTools), curves
flattened finely, laid out with the font's advances and pair kerning.

The default font is DejaVu Sans, which ships with matplotlib, so text works on any machine.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib.util import find_spec
from pathlib import Path

import numpy as np

from planner.errors import InputError
from planner.region import Region

DEFAULT_FONT = "DejaVu Sans"
_STEPS_PER_CURVE = 12
MAX_CHARACTERS = 200
#: Glyphs are laid out this many units high per em (only proportions matter downstream).
_SIZE = 100.0


def _default_font_file() -> Path:
    """DejaVu Sans from matplotlib's data folder, found without importing matplotlib (0.3 s)."""
    spec = find_spec("matplotlib")
    return Path(spec.submodule_search_locations[0]) / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"


def _font_file(font: str | None) -> Path:
    if font is None:
        return _default_font_file()
    if Path(font).is_dir():
        raise InputError(f"font {font}: is a folder; give a .ttf/.otf file inside it or a font family name")
    if Path(font).suffix.lower() in {".ttf", ".otf", ".ttc"} or "/" in font:
        path = Path(font)
        if not path.is_file():
            raise InputError(f"font file {font}: not found; give an existing .ttf/.otf file or a font family name")
        return path
    from matplotlib import font_manager  # only to find an installed family by name

    try:
        return Path(font_manager.findfont(font_manager.FontProperties(family=font), fallback_to_default=False))
    except ValueError:
        raise InputError(
            f"font {font!r}: no such font family on this machine; give a .ttf/.otf file path or omit it for {DEFAULT_FONT}"
        ) from None


class _Flattener:
    """A fontTools pen that turns a glyph's outline into closed polygons, curves as short lines.

    Points are scaled to ``_SIZE`` units per em and rounded to 1/64 as FreeType does (so glyphs
    come out as matplotlib and FreeType draw them), then moved right by ``dx``."""

    def __init__(self, scale: float, dx: float) -> None:
        from fontTools.pens.basePen import BasePen

        flattener = self

        class Pen(BasePen):
            def _moveTo(self, p):
                flattener.start(p)

            def _lineTo(self, p):
                flattener.current.append(flattener.px(p))

            def _curveToOne(self, p1, p2, p3):
                flattener.bezier((self._getCurrentPoint(), p1, p2, p3))

            def _qCurveToOne(self, p1, p2):
                flattener.bezier((self._getCurrentPoint(), p1, p2))

            def _closePath(self):
                flattener.close()

            _endPath = _closePath

        self.pen = Pen(None)
        self.scale, self.dx = scale, dx
        self.polygons: list[np.ndarray] = []
        self.current: list = []

    def px(self, p) -> np.ndarray:
        return np.round(np.asarray(p, dtype=float) * self.scale * 64) / 64

    def start(self, p) -> None:
        self.close()
        self.current = [self.px(p)]

    def bezier(self, controls) -> None:
        t = np.linspace(0.0, 1.0, _STEPS_PER_CURVE + 1)[1:, None]
        c = np.stack([self.px(p) for p in controls])
        if len(c) == 3:
            pts = (1 - t) ** 2 * c[0] + 2 * t * (1 - t) * c[1] + t**2 * c[2]
        else:
            pts = (1 - t) ** 3 * c[0] + 3 * t * (1 - t) ** 2 * c[1] + 3 * t**2 * (1 - t) * c[2] + t**3 * c[3]
        self.current.extend(pts)

    def close(self) -> None:
        if len(self.current) > 2:
            poly = np.vstack(self.current)
            self.polygons.append(poly + [self.dx, 0.0])
        self.current = []


@dataclass(frozen=True)
class _Face:
    """What laying out a line needs from a font file, read once per process."""

    glyphs: object  # fontTools glyph set: name -> drawable glyph
    cmap: dict  # code point -> glyph name
    advances: dict  # glyph name -> (advance, left side bearing)
    kerning: dict  # (left, right) glyph names -> adjustment
    units_per_em: int


@lru_cache(maxsize=8)
def _read_face(path: Path, font: str | None) -> _Face:
    import struct

    from fontTools.ttLib import TTFont, TTLibError

    try:
        face = TTFont(path, fontNumber=0, lazy=True)
        # Numbered glyph names: the real ones (the 'post' table, thousands of them) cost 0.15 s to read.
        face.setGlyphOrder([f"g{k}" for k in range(face["maxp"].numGlyphs)])
        cmap = face.getBestCmap() or {}
        kerning = {}
        if "kern" in face:  # pair kerning as FreeType's legacy kerning (and matplotlib) reads it
            for table in getattr(face["kern"], "kernTables", []):
                kerning.update(getattr(table, "kernTable", {}))
        return _Face(face.getGlyphSet(), cmap, face["hmtx"].metrics, kerning, face["head"].unitsPerEm)
    except (TTLibError, OSError, KeyError, ValueError, AssertionError, struct.error) as exc:
        raise InputError(f"font {font}: cannot be read ({exc}); give a valid .ttf/.otf file") from None


def text_region(text: str, font: str | None = None) -> Region:
    """The filled glyphs of ``text`` (one line), in font units with v up."""
    if not text or not text.strip():
        raise InputError("text is empty; give at least one visible character")
    if len(text) > MAX_CHARACTERS:
        raise InputError(f"text is {len(text)} characters long; give at most {MAX_CHARACTERS} (one line of a show)")
    face = _read_face(_font_file(font), font)
    _check_glyphs(text, face.cmap, font)
    scale = _SIZE / face.units_per_em
    polygons, x, previous = [], 0.0, None
    for ch in text:
        name = face.cmap.get(ord(ch), "g0")
        if previous is not None:  # FreeType's default kerning: whole units at this size
            x += np.floor(face.kerning.get((previous, name), 0) * scale + 0.5)
        flat = _Flattener(scale, x)
        try:
            face.glyphs[name].draw(flat.pen)
        except (KeyError, ValueError, IndexError, TypeError) as exc:
            raise InputError(f"font {font}: cannot draw {ch!r} ({exc}); give a valid .ttf/.otf file") from None
        flat.close()
        polygons += flat.polygons
        x += round(face.advances.get(name, (0, 0))[0] * scale * 65536) / 65536  # 16.16, as FreeType's linear advance
        previous = name
    polygons = [p for p in polygons if abs(_signed_area(p)) > 1e-9]
    if not polygons:
        raise InputError(
            f"text {text!r} has no visible glyphs in font {font or DEFAULT_FONT}; use characters the font contains"
        )
    return Region((tuple(polygons),))


def _check_glyphs(text: str, cmap: dict, font: str | None) -> None:
    """Characters the font lacks would be drawn as empty boxes: refuse them by name."""
    missing = sorted({c for c in text if not c.isprintable() or (not c.isspace() and ord(c) not in cmap)})
    if missing:
        names = ", ".join(f"{c!r} (U+{ord(c):04X})" for c in missing[:5])
        raise InputError(
            f"text {text!r}: font {font or DEFAULT_FONT} has no glyph for {names}; "
            "leave those characters out or give a font that has them"
        )


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
