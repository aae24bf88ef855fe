"""Dynamic limits and separation every planned trajectory must respect."""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Lines are timed this fraction under each limit, so that a show written to a file (times on
#: whole milliseconds, coordinates rounded) still meets the limits exactly (planner.keypoints).
HEADROOM = 0.005


@dataclass(frozen=True)
class Limits:
    v_xy_mps: float = 4.0
    v_z_mps: float = 2.5
    a_mps2: float = 3.0
    j_mps3: float = 6.0
    #: The paper's 2Rη: no two drones closer than this at any instant.
    min_separation_m: float = 1.5
    #: Keep-out ellipsoid height over width (1 = a sphere); >1 keeps drones out of each other's downwash.
    downwash_ratio: float = 1.0

    @property
    def top_speed_mps(self) -> float:
        """The fastest a drone moves within these limits (full horizontal and vertical at once)."""
        return math.hypot(self.v_xy_mps, self.v_z_mps)


#: Plausible values of each limit: outside them a show is a typo (0.001 m/s/s makes an 8-hour show,
#: a separation of 0 cannot be certified) or beyond what a light-show drone flies.
RANGES: dict[str, tuple[float, float]] = {
    "v_xy_mps": (0.1, 30.0),
    "v_z_mps": (0.1, 15.0),
    "a_mps2": (0.1, 30.0),
    "j_mps3": (0.1, 300.0),
    "min_separation_m": (0.1, 50.0),
    "downwash_ratio": (1.0, 10.0),
}
