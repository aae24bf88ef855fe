"""A simulated fleet standing on a show's ground slots, for flying a show without drones."""

from __future__ import annotations

from fleet.frames import show_to_ned
from fleet.sim.px4 import SimFleet
from planner.show import Show


def fleet_for_show(show: Show, speed: float = 1.0, stream_scale: float = 0.5) -> tuple[SimFleet, list[str]]:
    """Vehicles on the show's slots (the sim's origin is the show's), and the MAVSDK URL of each."""
    f = show.frame
    homes = show_to_ned(show.slots_m, f.heading_deg)
    sim = SimFleet(show.drones, origin=(f.origin_lat_deg, f.origin_lon_deg, f.origin_alt_m), homes_ned_m=homes,
                   speed=speed, stream_scale=stream_scale)
    return sim, [f"udpout://127.0.0.1:{port}" for _, port in sim.endpoints]
