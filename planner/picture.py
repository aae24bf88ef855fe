"""Pictures as domains: each selected pixel is a small square of the region, with its colour."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.errors import InputError

PIXEL_SELECTIONS = ("foreground", "bright")


@dataclass(frozen=True)
class Picture:
    """Selected pixels of an image; local coordinates are pixels, u right and v up."""

    rgb: np.ndarray  # (H, W, 3) uint8
    mask: np.ndarray  # (H, W) bool: pixels that become drones
    dim: int = 2

    def _uv(self) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = np.nonzero(self.mask)
        return cols.astype(float), (self.mask.shape[0] - 1 - rows).astype(float)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        u, v = self._uv()
        return np.array([u.min(), v.min()]), np.array([u.max() + 1.0, v.max() + 1.0])

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = np.nonzero(self.mask)
        pick = rng.integers(len(rows), size=n)
        h = self.mask.shape[0]
        jitter = rng.uniform(0.0, 1.0, size=(n, 2))
        pts = np.column_stack([cols[pick] + jitter[:, 0], h - 1 - rows[pick] + jitter[:, 1]])
        return pts, self.rgb[rows[pick], cols[pick]]

    def color_at(self, uv: np.ndarray) -> np.ndarray:
        """Colour of the pixel containing each local point."""
        cols = np.clip(np.floor(uv[:, 0]).astype(int), 0, self.mask.shape[1] - 1)
        rows = np.clip(self.mask.shape[0] - 1 - np.floor(uv[:, 1]).astype(int), 0, self.mask.shape[0] - 1)
        return self.rgb[rows, cols]


def picture_domain(rgba: np.ndarray, select: str = "foreground", threshold: float | None = None, name: str = "picture") -> Picture:
    """Choose the pixels that become drones.

    ``foreground``: opaque pixels whose colour differs from the picture's border colour by more
    than ``threshold`` (fraction of full scale, default 0.25). ``bright``: opaque pixels whose
    luminance exceeds ``threshold`` (default 0.5).
    """
    rgb = rgba[..., :3]
    opaque = rgba[..., 3] >= 128
    if select == "bright":
        lum = (rgb.astype(float) @ np.array([0.2126, 0.7152, 0.0722])) / 255.0
        mask = opaque & (lum > (0.5 if threshold is None else threshold))
    elif select == "foreground":
        border = np.concatenate([rgb[0], rgb[-1], rgb[:, 0], rgb[:, -1]]).astype(float)
        background = np.median(border, axis=0)
        distance = np.linalg.norm(rgb.astype(float) - background, axis=2) / (255.0 * np.sqrt(3.0))
        mask = opaque & (distance > (0.25 if threshold is None else threshold))
    else:
        raise InputError(f"{name}: pixels = {select!r} is not known; use one of {', '.join(PIXEL_SELECTIONS)}")
    if not mask.any():
        raise InputError(f"{name}: no pixel is selected as {select}; lower the threshold or use pixels = \"{'bright' if select == 'foreground' else 'foreground'}\"")
    return Picture(np.ascontiguousarray(rgb), mask)
