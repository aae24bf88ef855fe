"""The ground grid drones take off from and land on, and the staging layer above it."""

from __future__ import annotations

import math

import numpy as np

from planner.sampling import min_spacing


def ground_grid(
    drones: int, spacing_m: float, columns: int | None = None, center_m: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """Slot positions (N, 3) at z = 0, row by row, centred on ``center_m``."""
    cols = columns or math.ceil(math.sqrt(drones))
    rows = math.ceil(drones / cols)
    k = np.arange(drones)
    x = (k % cols - (cols - 1) / 2) * spacing_m + center_m[0]
    y = (k // cols - (rows - 1) / 2) * spacing_m + center_m[1]
    return np.column_stack([x, y, np.zeros(drones)])


def spare_spots(slots_m: np.ndarray, count: int) -> np.ndarray:
    """Where ground spares stand (count, 3): a column two grid steps beside the grid (-x, clear of
    the ways out, which go +y, and of the ring a way down may use, one step out), a step apart."""
    if count == 0:
        return np.empty((0, 3))
    xy = np.asarray(slots_m, float)[:, :2]
    step = min_spacing(xy) if len(xy) > 1 else 3.0
    x = xy[:, 0].min() - 2 * step
    y = xy[:, 1].min() + step * np.arange(count)
    return np.column_stack([np.full(count, x), y, np.zeros(count)])
