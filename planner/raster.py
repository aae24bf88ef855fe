"""Filled planar domains as pixel masks, and the medial band that keeps letters legible.

With few drones across a stroke (a "T" drawn by 12 drones), points spread over the whole stroke
zig-zag from edge to edge. Restricting candidates to the band near the stroke's medial axis, and
elsewhere to at least half a spacing inside the edge, puts drones on the centre line of thin
strokes and in a clean inset lattice in wide areas.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from PIL import Image, ImageDraw

from planner.region import Region

#: Pixels per expected spacing when a polygon region is rasterised.
PIXELS_PER_SPACING = 12
MAX_RASTER_SIDE = 2048
#: Depth (in spacings) past which the medial band no longer depends on it: 0.45 / 0.7.
BAND_CAP = 0.45 / 0.7
#: Pixel x offset work up to which depths are found by shifting the mask (no scipy.ndimage, whose
#: import costs ~0.3 s, more than a small show's whole plan); larger rasters use scipy's transforms.
SHIFT_WORK = 30_000_000


@dataclass(frozen=True)
class Raster:
    """A mask of pixels in local coordinates: pixel (row, col) covers
    ``origin + pixel * [col, row]`` to one pixel more (row 0 at the bottom, v up)."""

    mask: np.ndarray  # (H, W) bool
    origin: np.ndarray  # (2,)
    pixel: float
    rgb: np.ndarray | None = None  # (H, W, 3) uint8
    region: Region | None = None  # exact shape the mask was made from, if any
    dim: int = 2

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = np.nonzero(self.mask)
        lo = self.origin + self.pixel * np.array([cols.min(), rows.min()])
        hi = self.origin + self.pixel * np.array([cols.max() + 1, rows.max() + 1])
        return lo, hi

    def area(self) -> float:
        return float(self.mask.sum()) * self.pixel**2

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        rows, cols = np.nonzero(self.mask)
        out_pts, out_rgb, total = [], [], 0
        for _ in range(20):
            pick = rng.integers(len(rows), size=int((n - total) * 1.05) + 16)
            pts = self.origin + self.pixel * (
                np.column_stack([cols[pick], rows[pick]]) + rng.uniform(0.0, 1.0, (len(pick), 2))
            )
            keep = self.region.contains(pts) if self.region is not None else np.ones(len(pts), dtype=bool)
            out_pts.append(pts[keep])
            if self.rgb is not None:
                out_rgb.append(self.rgb[rows[pick][keep], cols[pick][keep]])
            total += int(keep.sum())
            if total >= n:
                break
        pts = np.concatenate(out_pts)[:n]
        return pts, (np.concatenate(out_rgb)[:n] if self.rgb is not None else None)

    def color_at(self, uv: np.ndarray) -> np.ndarray:
        """Colour of the pixel containing each local point."""
        col = np.clip(np.floor((uv[:, 0] - self.origin[0]) / self.pixel).astype(int), 0, self.mask.shape[1] - 1)
        row = np.clip(np.floor((uv[:, 1] - self.origin[1]) / self.pixel).astype(int), 0, self.mask.shape[0] - 1)
        return self.rgb[row, col]

    def medial_band(self, spacing: float) -> Raster:
        """Pixels at least ~half a spacing inside the edge, or near the centre line where thinner."""
        window = 2 * int(np.ceil(spacing / self.pixel)) + 1
        # Depths beyond CAP x spacing cannot change the band (0.7 x CAP = 0.45), so they are capped.
        inside, local_max = _depth_and_local_max(self.mask, int(np.ceil(BAND_CAP * spacing / self.pixel)), window)
        inside, local_max = inside * self.pixel, local_max * self.pixel
        band = self.mask & (inside >= np.minimum(0.45 * spacing, 0.7 * local_max))
        return replace(self, mask=band)


def rasterize(region: Region, spacing: float | None = None) -> Raster:
    """A mask of the region fine enough for ``spacing`` (local units); None uses 256 px across."""
    lo, hi = region.bounds()
    extent = float(np.max(hi - lo))
    pixel = extent / 256 if spacing is None else max(spacing / PIXELS_PER_SPACING, extent / MAX_RASTER_SIDE)
    origin = lo - 2 * pixel
    width, height = (int(v) for v in np.ceil((hi - lo) / pixel) + 4)
    mask = np.zeros((height, width), dtype=bool)
    for part in region.parts:
        filled = np.zeros_like(mask)
        for poly in part:
            canvas = Image.new("1", (width, height), 0)
            xy = (poly - origin) / pixel - 0.5  # PIL fills pixels whose centres are inside
            ImageDraw.Draw(canvas).polygon([tuple(p) for p in xy], fill=1)
            filled ^= np.asarray(canvas, dtype=bool)
        mask |= filled
    return Raster(mask, origin, pixel, region=region)


def _depth_and_local_max(mask: np.ndarray, cap_px: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's distance to the nearest background pixel (scipy's ``distance_transform_edt``,
    in pixels, capped at ``cap_px``) and its maximum over a ``window`` x ``window`` square."""
    dy, dx = np.mgrid[-cap_px : cap_px + 1, -cap_px : cap_px + 1]
    length = np.hypot(dx, dy).ravel()
    near = (length > 0) & (length <= cap_px)
    if mask.size * near.sum() > SHIFT_WORK:
        from scipy import ndimage

        depth = np.minimum(ndimage.distance_transform_edt(mask), cap_px)
        return depth, ndimage.maximum_filter(depth, size=window)
    height, width = mask.shape
    background = np.pad(~mask, cap_px, constant_values=False)  # outside the array is not background
    depth = np.where(mask, float(cap_px), 0.0)
    open_ = mask.copy()
    order = np.argsort(length[near], kind="stable")
    for oy, ox, dist in zip(dy.ravel()[near][order], dx.ravel()[near][order], length[near][order]):
        hit = open_ & background[cap_px + oy : cap_px + oy + height, cap_px + ox : cap_px + ox + width]
        depth[hit] = dist
        open_ &= ~hit
    return depth, _max_filter(depth, window)


def _max_filter(values: np.ndarray, window: int) -> np.ndarray:
    """Maximum over a square window centred on each pixel, clipped at the edges (as scipy's
    ``maximum_filter`` with its default reflecting edges)."""
    half = window // 2
    out = values
    for axis in (0, 1):
        padded = np.pad(out, [(half, half) if a == axis else (0, 0) for a in (0, 1)], constant_values=-np.inf)
        out = np.lib.stride_tricks.sliding_window_view(padded, window, axis=axis).max(axis=-1)
    return out
