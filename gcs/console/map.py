"""The map: the show from above or from the audience, planned and flown positions, the fence,
bubbles about to be left, spares and drones in trouble; zoom and pan from the keyboard."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from rich.text import Text
from textual.binding import Binding
from textual.widget import Widget

from gcs.console.canvas import Canvas, Window
from gcs.console.model import ConsoleModel

#: The plane of each view: show-frame axes (x along the audience, y away from it, z up).
VIEWS = {"top": (0, 1), "audience": (0, 2)}
#: A bubble is drawn once a drone has used this share of it.
BUBBLE_SHOWN = 0.5
STYLES = {
    "fence": "blue",
    "planned": "bright_black",
    "flown": "bold",
    "spare": "bold blue",
    "bubble": "yellow",
    "trouble": "bold red",
}
TROUBLE = ("held", "lost", "leaving")


@dataclass(frozen=True)
class MapState:
    """What the operator chose: the view, the zoom (x the fitted scale) and the pan (dots)."""

    view: str = "top"
    zoom: float = 1.0
    pan_dots: tuple[float, float] = (0.0, 0.0)


def _extent(model: ConsoleModel, axes: tuple[int, int]) -> np.ndarray:
    """Points the fitted window must hold: the fence (or the ground and ceiling), else the drones."""
    fence = model.layers.fence if model.layers is not None else None
    if fence is not None:
        xy = np.vstack(fence.polygons)
        if axes == (0, 1):
            return xy
        return np.array([[xy[:, 0].min(), 0.0], [xy[:, 0].max(), fence.max_altitude_m]])
    pos = [r.pos_show_m for r in model.rows] + [r.planned_show_m for r in model.rows]
    return np.array(pos, dtype=float).reshape(-1, 3)[:, axes]


def draw(model: ConsoleModel, state: MapState, width: int, height: int) -> tuple[Canvas, str]:
    """The map's canvas and its legend line."""
    axes = VIEWS[state.view]
    window = Window.fit(_extent(model, axes), width, height).zoomed(state.zoom).panned(*state.pan_dots)
    canvas = Canvas(width, height, window)
    layers = model.layers
    fence = layers.fence if layers is not None else None
    if fence is not None:
        if axes == (0, 1):
            for poly in fence.polygons:
                canvas.polyline(poly, STYLES["fence"], 1, closed=True)
        else:
            xs = np.vstack(fence.polygons)[:, 0]
            lo, hi, top = xs.min(), xs.max(), fence.max_altitude_m
            canvas.polyline(np.array([[lo, 0.0], [lo, top], [hi, top], [hi, 0.0]]), STYLES["fence"], 1)
    rows = model.rows

    def at(pick, field: str) -> np.ndarray:
        chosen = [getattr(r, field) for r in rows if pick(r)]
        return np.array(chosen, dtype=float).reshape(-1, 3)[:, axes]

    canvas.points(at(lambda r: True, "planned_show_m"), STYLES["planned"], 2)
    canvas.points(at(lambda r: r.kind in ("show", "joining", "out"), "pos_show_m"), STYLES["flown"], 3)
    canvas.points(at(lambda r: r.kind == "spare", "pos_show_m"), STYLES["spare"], 4)
    radius = layers.bubble_m if layers is not None else 0.0
    if radius > 0:
        for r in rows:
            if r.kind == "show" and r.error_m == r.error_m and r.error_m > BUBBLE_SHOWN * radius:
                centre = np.asarray(r.planned_show_m, dtype=float)[list(axes)]
                if np.isfinite(centre).all():
                    canvas.circle(centre, radius, STYLES["bubble"], 5)
    canvas.points(at(lambda r: r.kind in TROUBLE or bool(r.problem), "pos_show_m"), STYLES["trouble"], 6)
    dot = window.m_per_dot
    legend = (
        f"{state.view} view · dot {dot:.2g} m · x{state.zoom:g} · plan grey, spare blue, bubble yellow, "
        "trouble red · v +/- arrows 0"
    )
    return canvas, legend


class MapView(Widget, can_focus=True):
    DEFAULT_CSS = """
    MapView { height: 1fr; }
    """
    BINDINGS = [
        Binding("v", "view", "top/audience"),
        Binding("plus,equals_sign", "zoom(2.0)", "zoom in", show=False),
        Binding("minus", "zoom(0.5)", "zoom out", show=False),
        Binding("left", "pan(-1, 0)", show=False),
        Binding("right", "pan(1, 0)", show=False),
        Binding("up", "pan(0, 1)", show=False),
        Binding("down", "pan(0, -1)", show=False),
        Binding("0", "reset", "reset", show=False),
    ]

    def __init__(self, model: ConsoleModel, **kwargs) -> None:
        super().__init__(**kwargs)
        self.model, self.state = model, MapState()

    def render(self) -> Text:
        width, height = self.size.width, max(self.size.height - 1, 1)
        canvas, legend = draw(self.model, self.state, max(width, 1), height)
        text = canvas.text()
        text.append("\n" + legend[:width], style="dim")
        return text

    def _set(self, **changes) -> None:
        self.state = replace(self.state, **changes)
        self.refresh()

    def action_view(self) -> None:
        self._set(view="audience" if self.state.view == "top" else "top", pan_dots=(0.0, 0.0))

    def action_zoom(self, factor: float) -> None:
        self._set(zoom=min(max(self.state.zoom * factor, 0.25), 64.0))

    def action_pan(self, dx: int, dy: int) -> None:
        step = max(self.size.width, 8) / 4  # a quarter of the screen per key, at any zoom
        x, y = self.state.pan_dots
        self._set(pan_dots=(x + dx * step, y + dy * step))

    def action_reset(self) -> None:
        self._set(zoom=1.0, pan_dots=(0.0, 0.0))
