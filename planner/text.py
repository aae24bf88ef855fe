"""Text to polygons: glyph outlines from any TrueType/OpenType font, curves flattened finely.

The default font is DejaVu Sans, which ships with matplotlib, so text works on any machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import font_manager
from matplotlib.path import Path as MplPath
from matplotlib.textpath import TextPath

from planner.errors import InputError
from planner.region import Region

DEFAULT_FONT = "DejaVu Sans"
_STEPS_PER_CURVE = 12
MAX_CHARACTERS = 200


def _font_properties(font: str | None) -> font_manager.FontProperties:
    if font is None:
        return font_manager.FontProperties(family=DEFAULT_FONT)
    if Path(font).is_dir():
        raise InputError(f"font {font}: is a folder; give a .ttf/.otf file inside it or a font family name")
    if Path(font).suffix.lower() in {".ttf", ".otf", ".ttc"} or "/" in font:
        path = Path(font)
        if not path.is_file():
            raise InputError(f"font file {font}: not found; give an existing .ttf/.otf file or a font family name")
        return font_manager.FontProperties(fname=str(path))
    props = font_manager.FontProperties(family=font)
    try:
        font_manager.findfont(props, fallback_to_default=False)
    except ValueError:
        raise InputError(
            f"font {font!r}: no such font family on this machine; give a .ttf/.otf file path or omit it for {DEFAULT_FONT}"
        ) from None
    return props


def _flatten(path: MplPath) -> list[np.ndarray]:
    """Closed polygons from a path of lines and Bézier curves."""
    polygons: list[np.ndarray] = []
    current: list[np.ndarray] = []
    t = np.linspace(0.0, 1.0, _STEPS_PER_CURVE + 1)[1:]
    for bezier, code in path.iter_bezier():
        if code == MplPath.MOVETO:
            if len(current) > 2:
                polygons.append(np.vstack(current))
            current = [bezier.control_points[-1:]]
        elif code == MplPath.CLOSEPOLY:
            current.append(bezier.control_points[-1:])
            if len(current) > 2:
                polygons.append(np.vstack(current))
            current = []
        elif code == MplPath.LINETO:
            current.append(bezier.control_points[-1:])
        else:
            current.append(bezier(t))
    if len(current) > 2:
        polygons.append(np.vstack(current))
    return polygons


def text_region(text: str, font: str | None = None) -> Region:
    """The filled glyphs of ``text`` (one line), in font units with v up."""
    if not text or not text.strip():
        raise InputError("text is empty; give at least one visible character")
    if len(text) > MAX_CHARACTERS:
        raise InputError(f"text is {len(text)} characters long; give at most {MAX_CHARACTERS} (one line of a show)")
    props = _font_properties(font)
    _check_glyphs(text, props, font)
    try:
        path = TextPath((0.0, 0.0), text, size=100.0, prop=props)
    except (RuntimeError, OSError, ValueError) as exc:
        raise InputError(f"font {font}: cannot be read ({exc}); give a valid .ttf/.otf file") from None
    polygons = [p for p in _flatten(path) if abs(_signed_area(p)) > 1e-9]
    if not polygons:
        raise InputError(
            f"text {text!r} has no visible glyphs in font {font or DEFAULT_FONT}; use characters the font contains"
        )
    return Region((tuple(polygons),))


def _check_glyphs(text: str, props: font_manager.FontProperties, font: str | None) -> None:
    """Characters the font lacks would be drawn as empty boxes: refuse them by name."""
    from matplotlib.ft2font import FT2Font

    try:
        face = FT2Font(font_manager.findfont(props))
    except (RuntimeError, OSError, ValueError) as exc:
        raise InputError(f"font {font}: cannot be read ({exc}); give a valid .ttf/.otf file") from None
    missing = sorted({c for c in text if not c.isprintable() or (not c.isspace() and face.get_char_index(ord(c)) == 0)})
    if missing:
        names = ", ".join(f"{c!r} (U+{ord(c):04X})" for c in missing[:5])
        raise InputError(
            f"text {text!r}: font {font or DEFAULT_FONT} has no glyph for {names}; "
            "leave those characters out or give a font that has them"
        )


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
