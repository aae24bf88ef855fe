"""The first geofence layer: a bubble around each drone's plan, watched by the GCS.

A drone must stay within ``radius_m`` of where its plan puts it now. The certificate says every
two planned positions are at least ``certified_min_m`` apart at every instant, so two drones
each inside their bubbles are never closer than ``certified_min_m - 2 radius_m``: the default
radius keeps that at ``HARD_CLEARANCE_M``, the distance two bodies must never come within. A
drone outside its bubble for ``grace_s`` is taken out of the show (re-entering in time cancels):
the fleet holds it (``Fleet._watch_bubbles``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Two drones' centres must never come closer than this (m): frames and propellers of show
#: drones (about 0.3 m across) with room to spare.
HARD_CLEARANCE_M = 0.8
#: Outside the bubble this long (s) before a drone is taken out: a gust is not a failure.
GRACE_S = 0.3
#: How far a drone hovering in PX4's Hold (or landing straight down) strays from where it stopped
#: (m): PX4's position hold in still air, with room.
HOVER_ERROR_M = 0.2
#: After the GCS's own stream stalled for g seconds, PX4 brings a drone back onto its plan within
#: CATCH_UP_S + CATCH_UP_PER_S * g once setpoints come again (measured on the digits at 2.5 m/s:
#: 2.2 m behind after a 1.5 s stall, back within 0.6 m 3.5 s later).
CATCH_UP_S = 1.0
CATCH_UP_PER_S = 3.0


def bubble_radius_m(certified_min_m: float, clearance_m: float = HARD_CLEARANCE_M) -> float:
    """The largest radius with which two drones in their bubbles keep ``clearance_m`` apart."""
    return max((certified_min_m - clearance_m) / 2.0, 0.0)


def held_clearance_m(radius_m: float, uncertainty_m: float, clearance_m: float = HARD_CLEARANCE_M) -> float:
    """How far the plan of every drone in its bubble (``radius_m``) must stay from a drone held
    off its plan where it hovers, or from the column it comes straight down, for the two to keep
    ``clearance_m`` apart: the held one is within its hover error and the ``uncertainty_m`` of its
    reported position."""
    return clearance_m + radius_m + HOVER_ERROR_M + uncertainty_m


@dataclass
class Bubbles:
    radius_m: float
    grace_s: float = GRACE_S
    outside_since: dict[int, float] = field(default_factory=dict)  # sysid -> show time it left
    tripped: set[int] = field(default_factory=set)
    excused_until_s: float = float("-inf")

    def excuse(self, until_s: float) -> None:
        """The GCS sent no setpoints for a while (it stalled): every drone fell behind a plan it
        was not given, through no fault of its own; none is judged before ``until_s``."""
        self.excused_until_s = max(self.excused_until_s, until_s)

    def check(self, t_s: float, errors_m: dict[int, float]) -> list[int]:
        """The drones (sysids) whose bubble has just been left for longer than the grace, once each."""
        if t_s < self.excused_until_s:
            self.outside_since.clear()
            return []
        out = []
        for sysid, error in errors_m.items():
            if error <= self.radius_m:
                self.outside_since.pop(sysid, None)
                continue
            since = self.outside_since.setdefault(sysid, t_s)
            if t_s - since >= self.grace_s and sysid not in self.tripped:
                self.tripped.add(sysid)
                out.append(sysid)
        return out
