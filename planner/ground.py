"""The ground grid drones take off from and land on, and the staging layer above it."""

from __future__ import annotations

import math

import numpy as np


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
