"""Dynamic limits and separation every planned trajectory must respect."""

from __future__ import annotations

from dataclasses import dataclass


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
