"""Pictures as domains: each selected pixel is a small square of the region, with its colour."""

from __future__ import annotations

import numpy as np

from planner.choices import PIXEL_SELECTIONS
from planner.errors import InputError
from planner.raster import Raster


def picture_domain(
    rgba: np.ndarray, select: str = "foreground", threshold: float | None = None, name: str = "picture"
) -> Raster:
    """Choose the pixels that become drones.

    ``foreground``: opaque pixels whose colour differs from the picture's border colour by more
    than ``threshold`` (fraction of full scale, default 0.25). ``bright``: opaque pixels whose
    brightest channel exceeds ``threshold`` (default 0.5): how lit an LED showing that colour is,
    so pure red and pure blue count as bright (their luminance, 0.21 and 0.07, would not).
    """
    rgb = rgba[..., :3]
    opaque = rgba[..., 3] >= 128
    if select == "bright":
        value = rgb.max(axis=2) / 255.0
        mask = opaque & (value > (0.5 if threshold is None else threshold))
    elif select == "foreground":
        border = np.concatenate([rgb[0], rgb[-1], rgb[:, 0], rgb[:, -1]]).astype(float)
        background = np.median(border, axis=0)
        distance = np.linalg.norm(rgb.astype(float) - background, axis=2) / (255.0 * np.sqrt(3.0))
        mask = opaque & (distance > (0.25 if threshold is None else threshold))
    else:
        raise InputError(f"{name}: pixels = {select!r} is not known; use one of {', '.join(PIXEL_SELECTIONS)}")
    if not mask.any():
        raise InputError(
            f'{name}: no pixel is selected as {select}; lower the threshold or use pixels = "{"bright" if select == "foreground" else "foreground"}"'
        )
    # Row 0 of a picture is its top; a raster counts rows from the bottom (v up), one unit a pixel.
    return Raster(np.ascontiguousarray(mask[::-1]), np.zeros(2), 1.0, rgb=np.ascontiguousarray(rgb[::-1]))
