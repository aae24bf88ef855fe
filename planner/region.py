"""Planar regions and outlines made of polygons: glyphs, built-in shapes, SVG paths.

A ``Region`` is a union of parts; each part is a set of closed polygons combined with the even-odd
rule (so a glyph's counters, like the hole in "O", stay empty). An ``Outline`` is a set of
polylines; the outline of a region keeps only the edges that are not buried inside another part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Polygon = np.ndarray  # (K, 2) vertices, implicitly closed


def _inside_part(part: tuple[Polygon, ...], pts: np.ndarray) -> np.ndarray:
    """Even-odd rule over all the part's polygons: a ray from each point toward +x crosses their
    edges an odd number of times when the point is inside (an edge holds its lower end only).
    Points sorted by height, each edge flips just the points level with it."""
    order = np.argsort(pts[:, 1], kind="stable")
    xs, ys = pts[order, 0], pts[order, 1]
    inside = np.zeros(len(pts), dtype=bool)
    for poly in part:
        a, b = poly, np.roll(poly, -1, axis=0)
        lo, hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
        first, last = np.searchsorted(ys, lo, side="left"), np.searchsorted(ys, hi, side="left")
        for k in np.nonzero(last > first)[0]:
            i, j = first[k], last[k]
            (ax, ay), (bx, by) = a[k], b[k]
            inside[i:j] ^= xs[i:j] < ax + (ys[i:j] - ay) * (bx - ax) / (by - ay)
    out = np.empty_like(inside)
    out[order] = inside
    return out


@dataclass(frozen=True)
class Region:
    """A filled planar region (union of even-odd polygon sets)."""

    parts: tuple[tuple[Polygon, ...], ...]
    dim: int = 2

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        allv = np.concatenate([p for part in self.parts for p in part])
        return allv.min(axis=0), allv.max(axis=0)

    def contains(self, pts: np.ndarray) -> np.ndarray:
        inside = np.zeros(len(pts), dtype=bool)
        for part in self.parts:
            inside |= _inside_part(part, pts)
        return inside

    def outline(self) -> Outline:
        """Boundary of the union: every polygon edge, minus what lies inside another part."""
        lines, exclude = [], []
        for k, part in enumerate(self.parts):
            others = self.parts[:k] + self.parts[k + 1 :]
            hide = Region(others) if others else None
            for poly in part:
                lines.append(np.vstack([poly, poly[:1]]))
                exclude.append(hide)
        return Outline(tuple(lines), tuple(exclude))


@dataclass(frozen=True)
class Outline:
    """Polylines to sample along (closed ones repeat their first vertex at the end).

    ``exclude[i]``, if not None, is a region whose interior hides part of polyline i.
    """

    lines: tuple[np.ndarray, ...]
    exclude: tuple[Region | None, ...] = ()
    dim: int = 1

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        allv = np.concatenate(self.lines)
        return allv.min(axis=0), allv.max(axis=0)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, None]:
        seg_a = np.concatenate([ln[:-1] for ln in self.lines])
        seg_b = np.concatenate([ln[1:] for ln in self.lines])
        owner = np.concatenate([np.full(len(ln) - 1, i) for i, ln in enumerate(self.lines)])
        length = np.linalg.norm(seg_b - seg_a, axis=1)
        cum = np.cumsum(length)
        pos = np.sort(rng.uniform(0.0, cum[-1], size=int(n * 1.2) + 16))
        seg = np.minimum(np.searchsorted(cum, pos), len(cum) - 1)
        frac = np.clip((pos - (cum[seg] - length[seg])) / np.maximum(length[seg], 1e-300), 0.0, 1.0)
        pts = seg_a[seg] + frac[:, None] * (seg_b[seg] - seg_a[seg])
        keep = np.ones(len(pts), dtype=bool)
        for i, region in enumerate(self.exclude):
            if region is not None:
                sel = owner[seg] == i
                keep[sel] = ~region.contains(pts[sel])
        # Positions are sorted along the lines: a random subset, not the first n (which left the
        # last ~15 % of the length, a whole small shape at the end of an SVG, without candidates).
        kept = np.nonzero(keep)[0]
        if len(kept) > n:
            kept = np.sort(rng.choice(kept, n, replace=False))
        return pts[kept], None


def ellipse(center: tuple[float, float], axes: tuple[float, float], angle_deg: float = 0.0, k: int = 256) -> Polygon:
    """Polygon approximating an ellipse."""
    t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    x, y = axes[0] * np.cos(t), axes[1] * np.sin(t)
    a = np.radians(angle_deg)
    return np.column_stack([center[0] + x * np.cos(a) - y * np.sin(a), center[1] + x * np.sin(a) + y * np.cos(a)])
