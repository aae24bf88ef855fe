"""The one place the show frame meets PX4's NED: x right as the audience sees it, y away from the
audience (pointing at ``heading_deg``), z up  <->  north, east, down."""

from __future__ import annotations

import numpy as np


def show_to_ned(v: np.ndarray, heading_deg: float) -> np.ndarray:
    h = np.radians(heading_deg)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([-x * np.sin(h) + y * np.cos(h), x * np.cos(h) + y * np.sin(h), -z], axis=-1)


def ned_to_show(v: np.ndarray, heading_deg: float) -> np.ndarray:
    h = np.radians(heading_deg)
    n, e, d = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([-n * np.sin(h) + e * np.cos(h), n * np.cos(h) + e * np.sin(h), -d], axis=-1)
