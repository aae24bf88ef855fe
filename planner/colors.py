"""Colours as users write them: ``#rgb``, ``#rrggbb``, CSS names (``red``), ``rgb(...)``, ``hsl(...)``.

Pillow's parser, not matplotlib's: the same names, for a tenth of the import time.
"""

from __future__ import annotations


def parse_rgb(text: object) -> tuple[int, int, int] | None:
    """The 0-255 RGB of a colour, or None if ``text`` is not one (any alpha is dropped)."""
    from PIL import ImageColor

    if not isinstance(text, str):
        return None
    try:
        return ImageColor.getrgb(text.strip())[:3]
    except ValueError:
        return None
