"""The medial band found without scipy.ndimage is the band scipy's transforms give."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from planner import raster
from planner.raster import Raster


def _scipy_band(mask: np.ndarray, pixel: float, spacing: float) -> np.ndarray:
    inside = ndimage.distance_transform_edt(mask) * pixel
    local_max = ndimage.maximum_filter(inside, size=2 * int(np.ceil(spacing / pixel)) + 1)
    return mask & (inside >= np.minimum(0.45 * spacing, 0.7 * local_max))


@settings(max_examples=40, deadline=None)
@given(
    height=st.integers(3, 60),
    width=st.integers(3, 60),
    blobs=st.integers(1, 6),
    px_per_spacing=st.floats(2.0, 12.0),
    seed=st.integers(0, 10_000),
)
def test_medial_band_matches_scipy(height, width, blobs, px_per_spacing, seed):
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[:height, :width]
    mask = np.zeros((height, width), bool)
    for _ in range(blobs):  # rectangles and discs, some touching the edge
        r, c, size = rng.uniform(0, height), rng.uniform(0, width), rng.uniform(1, 20)
        mask |= (
            ((rows - r) ** 2 + (cols - c) ** 2 < size**2)
            if rng.random() < 0.5
            else (abs(rows - r) < size) & (abs(cols - c) < size / 2)
        )
    assume(not mask.all())  # scipy's transform has no answer without background
    pixel = 0.25
    band = Raster(mask, np.zeros(2), pixel).medial_band(px_per_spacing * pixel).mask
    np.testing.assert_array_equal(band, _scipy_band(mask, pixel, px_per_spacing * pixel))


def test_large_rasters_take_scipys_transforms(monkeypatch):
    mask = np.zeros((40, 50), bool)
    mask[5:30, 8:45] = True
    shifted = Raster(mask, np.zeros(2), 0.5).medial_band(3.0).mask
    monkeypatch.setattr(raster, "SHIFT_WORK", 0)
    assert (Raster(mask, np.zeros(2), 0.5).medial_band(3.0).mask == shifted).all()
