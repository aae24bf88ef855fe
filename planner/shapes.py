"""Built-in planar shapes, as regions in unit-ish local coordinates (v up)."""

from __future__ import annotations

import numpy as np

from planner.errors import InputError
from planner.region import Region, ellipse

_K = 512


def _circle(r: float = 1.0, c: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    return ellipse(c, (r, r), k=_K)


def circle() -> Region:
    return Region(((_circle(),),))


def ring() -> Region:
    return Region(((_circle(1.0), _circle(0.62)),))


def star(points: int = 5, inner: float = 0.382) -> Region:
    t = np.pi / 2 + np.arange(2 * points) * np.pi / points
    r = np.where(np.arange(2 * points) % 2 == 0, 1.0, inner)
    return Region(((np.column_stack([r * np.cos(t), r * np.sin(t)]),),))


def _arc(ring_pts: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The one contiguous run of kept points on a closed ring, in ring order."""
    start = int(np.flatnonzero(keep & ~np.roll(keep, 1))[0])
    return np.roll(ring_pts, -start, axis=0)[np.roll(keep, -start)]


def crescent() -> Region:
    """A waxing crescent moon: the unit disc minus a disc shifted right and up."""
    outer_c, inner_c, inner_r = np.array([0.0, 0.0]), np.array([0.42, 0.18]), 0.86
    t = np.linspace(0.0, 2 * np.pi, 4 * _K, endpoint=False)
    unit = np.column_stack([np.cos(t), np.sin(t)])
    outer = outer_c + unit
    inner = inner_c + inner_r * unit
    outer_arc = _arc(outer, np.linalg.norm(outer - inner_c, axis=1) > inner_r)
    inner_arc = _arc(inner, np.linalg.norm(inner - outer_c, axis=1) < 1.0)
    return Region(((np.vstack([outer_arc, inner_arc[::-1]]),),))


def heart() -> Region:
    t = np.linspace(0.0, 2 * np.pi, _K, endpoint=False)
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    return Region(((np.column_stack([x, y]) / 16.0,),))


def butterfly() -> Region:
    """Four elliptic wings and a slender body, joined as a union."""
    wings = [
        ellipse((0.52, 0.30), (0.50, 0.34), 28.0),
        ellipse((-0.52, 0.30), (0.50, 0.34), -28.0),
        ellipse((0.36, -0.34), (0.34, 0.25), -35.0),
        ellipse((-0.36, -0.34), (0.34, 0.25), 35.0),
        ellipse((0.0, 0.0), (0.07, 0.58)),
    ]
    return Region(tuple((w,) for w in wings))


SHAPES = {
    "circle": circle,
    "ring": ring,
    "star": star,
    "crescent": crescent,
    "moon": crescent,
    "heart": heart,
    "butterfly": butterfly,
}


def shape_region(name: str) -> Region:
    try:
        return SHAPES[name]()
    except KeyError:
        raise InputError(f"unknown shape {name!r}; use one of {', '.join(sorted(SHAPES))}") from None
