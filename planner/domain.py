"""What every formation source provides: a domain that can be sampled uniformly.

A domain lives in its own local coordinates (2D ``(u, v)`` with v up, or 3D model coordinates
with z up) and its own units; placement into the show frame happens later, by a similarity
transform, so spacing scales exactly with size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Domain(Protocol):
    #: 1 for curves, 2 for areas and surfaces, 3 for volumes: how the count scales with size.
    dim: int

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(lo, hi)`` in local units."""

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """About ``n`` uniformly distributed points on the domain, with an RGB colour each or None."""


@dataclass(frozen=True)
class PointSet:
    """A finite set of points, e.g. from a point file: the candidates are the points themselves."""

    points: np.ndarray
    colors: np.ndarray | None = None
    dim: int = 2

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.points.min(axis=0), self.points.max(axis=0)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        return self.points, self.colors
