"""The second geofence layer: where each drone could be before it can stop, against the fence.

From a drone's position and velocity, its stopping point (``planner.geofence.stopping_points``:
the link's latency, then braking at the show's acceleration limit) must stay ``margin_m`` inside
the show's fence. A predicted breach acts before the breach: PX4's own Hold stops the drone
(the fleet sends it no more setpoints); many at once and the whole show aborts to the ground.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.geofence import LATENCY_S, PREDICTIVE_MARGIN_M, Geofence, fence_clearance_m, stopping_points

#: This many predicted breaches at once (or this share of the fleet) abort the show instead.
ABORT_AT = 3
ABORT_SHARE = 0.1


@dataclass
class PredictiveFence:
    fence: Geofence
    decel_mps2: float
    margin_m: float = PREDICTIVE_MARGIN_M
    latency_s: float = LATENCY_S
    tripped: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        # The polygon test loads matplotlib on first use (0.3-0.5 s): here, before the flight,
        # not in the stream's first tick (it held the first setpoints of every show that long).
        self.clearance_m(np.zeros((1, 3)), np.zeros((1, 3)))

    def clearance_m(self, pos_m: np.ndarray, vel_mps: np.ndarray) -> np.ndarray:
        """How far inside the fence each drone's stopping point is (negative: past it)."""
        return fence_clearance_m(stopping_points(pos_m, vel_mps, self.decel_mps2, self.latency_s), self.fence)

    def check(self, sysids: list[int], pos_m: np.ndarray, vel_mps: np.ndarray) -> list[tuple[int, float]]:
        """Drones (sysid, predicted clearance m) whose stopping point has just come within the
        margin, once each."""
        if not sysids:
            return []
        clearance = self.clearance_m(pos_m, vel_mps)
        out = []
        for sysid, c in zip(sysids, clearance.tolist()):
            if c < self.margin_m and sysid not in self.tripped:
                self.tripped.add(sysid)
                out.append((sysid, c))
        return out

    def aborts(self, breaches: int, drones: int) -> bool:
        """Whether this many breaches at once are the show's problem, not a drone's."""
        return breaches >= ABORT_AT or (breaches >= 2 and breaches >= ABORT_SHARE * drones)
