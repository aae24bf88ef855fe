"""The geofence view: the three layers, their margins, and the drones nearest to tripping each.

Bubble: tracking error against the bubble's radius. Predictive: how far inside the fence each
drone's stopping point is (its velocity, the link's latency, braking at the show's limit),
against the margin. Hard: how far inside PX4's own fence each drone is. Layers are ordered: the
bubble trips first, the predictive fence before the hard one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rich.text import Text
from textual.widgets import Static

from fleet.predictive_fence import PredictiveFence
from gcs.console.model import ConsoleModel
from planner.geofence import fence_clearance_m

#: Drones listed per layer.
NEAREST = 5


@dataclass(frozen=True)
class LayerLine:
    layer: str
    rule: str  # what trips it, in words
    nearest: tuple[tuple[int, float], ...]  # (sysid, distance left before it trips, m), nearest first


def layer_lines(model: ConsoleModel) -> list[LayerLine]:
    layers = model.layers
    if layers is None:
        return []
    flying = [r for r in model.rows if r.kind in ("show", "joining", "leaving")]
    sysids = np.array([r.sysid for r in flying], dtype=int)
    pos = np.array([r.pos_show_m for r in flying], dtype=float).reshape(-1, 3)
    vel = np.array([r.vel_show_mps for r in flying], dtype=float).reshape(-1, 3)
    error = np.array([r.error_m for r in flying], dtype=float)

    def nearest(left: np.ndarray) -> tuple[tuple[int, float], ...]:
        known = np.isfinite(left)
        order = np.argsort(left[known])[:NEAREST]
        return tuple((int(sysids[known][k]), float(left[known][k])) for k in order)

    out = [
        LayerLine(
            "bubble",
            f"{layers.bubble_m:.2f} m around each drone's plan" if layers.bubble_m > 0 else "off",
            nearest(layers.bubble_m - error) if layers.bubble_m > 0 else (),
        )
    ]
    fence = layers.fence
    if fence is None:
        out.append(LayerLine("predictive", "no fence in this show", ()))
        out.append(LayerLine("hard (PX4)", "no fence in this show", ()))
        return out
    known = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
    predicted = np.full(len(flying), np.nan)
    if known.any():  # the predictive layer's own clearance, less its margin
        layer = PredictiveFence(fence, layers.decel_mps2, layers.predictive_margin_m, layers.latency_s)
        predicted[known] = layer.clearance_m(pos[known], vel[known]) - layer.margin_m
    inside = np.full(len(flying), np.nan)
    seen = np.isfinite(pos).all(axis=1)
    if seen.any():
        inside[seen] = fence_clearance_m(pos[seen], fence)
    out.append(
        LayerLine(
            "predictive",
            f"stopping point {layers.predictive_margin_m:g} m inside "
            f"({layers.latency_s:g} s, then braking at {layers.decel_mps2:g} m/s²)",
            nearest(predicted),
        )
    )
    sides = len(fence.polygons[0]) if fence.polygons else 0
    out.append(
        LayerLine(
            "hard (PX4)",
            f"{sides}-sided polygon, ceiling {fence.max_altitude_m:g} m, PX4 action {fence.action}",
            nearest(inside),
        )
    )
    return out


class FencePanel(Static):
    DEFAULT_CSS = """
    FencePanel { height: 1fr; padding: 0 1; }
    """

    def show(self, model: ConsoleModel) -> None:
        text = Text()
        lines = layer_lines(model)
        if not lines:
            self.update(Text("the geofence layers come with the fleet service", style="dim"))
            return
        for line in lines:
            text.append(f"{line.layer:<11}", style="bold")
            text.append(f"{line.rule}\n")
            near = "  ".join(f"{sysid}: {left:.1f}" for sysid, left in line.nearest) or "–"
            style = "bold red" if line.nearest and line.nearest[0][1] < 0 else ""
            text.append(f"{'':<11}m left: ", style="dim")
            text.append(f"{near}\n", style=style)
        self.update(text)
