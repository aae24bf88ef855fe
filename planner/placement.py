"""Placing a source's local geometry into the show frame.

Show frame: metres, x to the right as the audience sees it, y away from the audience, z up.
A placement is a similarity transform (uniform scale, rotation, translation), so spacing scales
exactly with ``size_m`` and a pattern sampled once can be reported at any size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Without an explicit centre, a formation is centred above the origin with its bottom this high.
DEFAULT_BOTTOM_M = 10.0


def rotation_matrix(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Yaw about z, then pitch about x (tilting the top away from the audience), then roll about y."""
    y, p, r = np.radians([yaw_deg, pitch_deg, roll_deg])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    ry = np.array([[np.cos(r), 0, np.sin(r)], [0, 1, 0], [-np.sin(r), 0, np.cos(r)]])
    return rz @ rx @ ry


@dataclass(frozen=True)
class Placement:
    """Where and how big a formation is; the resolved transform is ``Transform``."""

    size_m: float | None = 10.0
    center_m: tuple[float, float, float] | None = None
    plane: str = "vertical"
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def fit(self, lo: np.ndarray, hi: np.ndarray) -> Transform:
        """The transform that puts a box ``[lo, hi]`` of local geometry at this size and centre.

        ``size_m`` is the largest extent of the box; ``None`` keeps local units (metres) and, with
        no ``center_m`` either, the local position.
        """
        rot = rotation_matrix(self.yaw_deg, self.pitch_deg, self.roll_deg) @ _embedding(len(lo), self.plane)
        local_center = (lo + hi) / 2
        extent = float(np.max(hi - lo))
        scale = 1.0 if self.size_m is None or extent <= 0 else self.size_m / extent
        linear = scale * rot
        if self.center_m is not None:
            center = np.asarray(self.center_m, dtype=float)
        elif self.size_m is None:
            center = rot @ local_center
        else:
            corners = np.array(np.meshgrid(*zip(lo, hi))).reshape(len(lo), -1)
            height = float(np.ptp((linear @ corners)[2]))
            center = np.array([0.0, 0.0, DEFAULT_BOTTOM_M + height / 2])
        return Transform(linear=linear, offset=center - linear @ local_center, scale=scale)


def _embedding(dims: int, plane: str) -> np.ndarray:
    """Local axes to show axes: 2D (u, v) stands in the x-z plane or lies in the x-y plane."""
    if dims == 3:
        return np.eye(3)
    if plane == "horizontal":
        return np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    return np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])


@dataclass(frozen=True)
class Transform:
    linear: np.ndarray  # (3, d): local to show frame, includes the scale
    offset: np.ndarray  # (3,)
    scale: float

    def apply(self, local: np.ndarray) -> np.ndarray:
        return local @ self.linear.T + self.offset

    def inverse(self, pos_m: np.ndarray) -> np.ndarray:
        """Local coordinates of show-frame points (least squares for planar sources)."""
        return np.linalg.lstsq(self.linear, (pos_m - self.offset).T, rcond=None)[0].T
