"""Points and lines drawn in a terminal with braille characters: 2x4 dots a cell, so an 80x13
map holds 160x52 dots. A terminal cell is about twice as tall as it is wide, so a dot is square
and one scale serves both axes. Each cell takes the colour of the most important thing drawn in
it (a lost drone over a planned position over the fence).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rich.text import Text

#: A dot's bit in its cell's braille character, by [row][column] (Unicode's dot numbering).
BITS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]], dtype=np.uint8)
BRAILLE_BASE = 0x2800


@dataclass(frozen=True)
class Window:
    """The part of a plane a canvas shows: its centre (m) and metres per dot."""

    centre_m: tuple[float, float]
    m_per_dot: float

    @staticmethod
    def fit(points_m: np.ndarray, width: int, height: int, margin: float = 0.05) -> Window:
        """The window showing every finite point, with a margin (a 10 m square when none)."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if not len(pts):
            return Window((0.0, 0.0), 10.0 / max(2 * width, 1))
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = np.maximum(hi - lo, 1.0) * (1.0 + 2.0 * margin)
        m_per_dot = max(span[0] / (2 * width), span[1] / (4 * height))
        return Window(tuple(((lo + hi) / 2.0).tolist()), float(m_per_dot))

    def zoomed(self, factor: float) -> Window:
        return Window(self.centre_m, self.m_per_dot / factor)

    def panned(self, dx_dots: float, dy_dots: float) -> Window:
        x, y = self.centre_m
        return Window((x + dx_dots * self.m_per_dot, y + dy_dots * self.m_per_dot), self.m_per_dot)


class Canvas:
    def __init__(self, width: int, height: int, window: Window) -> None:
        self.width, self.height, self.window = width, height, window
        self.bits = np.zeros((height, width), dtype=np.uint8)
        self.rank = np.zeros((height, width), dtype=np.int16)
        self.styles: dict[int, str] = {0: ""}

    def _dots(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dot column and row of each point (y up on the plane, down on the screen), inside only."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        (cx, cy), m = self.window.centre_m, self.window.m_per_dot
        col = np.floor((pts[:, 0] - cx) / m + self.width).astype(np.int64)  # the centre at dot (width, 2 height)
        row = np.floor((cy - pts[:, 1]) / m + 2 * self.height).astype(np.int64)
        inside = (col >= 0) & (col < 2 * self.width) & (row >= 0) & (row < 4 * self.height)
        return col[inside], row[inside]

    def points(self, points_m: np.ndarray, style: str, rank: int) -> int:
        """Draw points; returns how many fell inside the window."""
        col, row = self._dots(points_m)
        cells = (row // 4, col // 2)
        np.bitwise_or.at(self.bits, cells, BITS[row % 4, col % 2])
        np.maximum.at(self.rank, cells, rank)
        self.styles[rank] = style
        return len(col)

    def polyline(self, points_m: np.ndarray, style: str, rank: int, closed: bool = False) -> None:
        """Segments between consecutive points, sampled at half a dot."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
        if closed and len(pts) > 2:
            pts = np.vstack([pts, pts[:1]])
        for a, b in zip(pts[:-1], pts[1:]):
            n = int(np.ceil(np.linalg.norm(b - a) / (self.window.m_per_dot / 2.0))) + 1
            self.points(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a), style, rank)

    def circle(self, centre_m, radius_m: float, style: str, rank: int) -> None:
        n = max(8, int(2 * np.pi * radius_m / (self.window.m_per_dot / 2.0)))
        a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        self.points(
            np.column_stack([centre_m[0] + radius_m * np.cos(a), centre_m[1] + radius_m * np.sin(a)]), style, rank
        )

    def lines(self) -> list[str]:
        """The canvas as plain text, one string a row."""
        return ["".join(chr(BRAILLE_BASE + int(b)) if b else " " for b in row) for row in self.bits]

    def text(self) -> Text:
        out = Text()
        for y, line in enumerate(self.lines()):
            ranks = self.rank[y]
            start = 0
            for x in range(1, self.width + 1):  # runs of one style
                if x == self.width or ranks[x] != ranks[start]:
                    out.append(line[start:x], style=self.styles.get(int(ranks[start]), ""))
                    start = x
            if y < self.height - 1:
                out.append("\n")
        return out
