"""A simulated fleet standing on a show's ground slots, for flying a show without drones."""

from __future__ import annotations

from fleet.frames import show_to_ned
from fleet.ports import free_port_block, listen_urls
from fleet.sim.px4 import SimFleet
from planner.show import Show


def placement_for_show(show: Show) -> dict:
    """SimFleet keywords that stand one vehicle on each of the show's ground slots, with the
    simulator's origin at the show's."""
    return {"origin": show.frame.origin, "homes_ned_m": show_to_ned(show.slots_m, show.frame.heading_deg)}


def fleet_for_show(show: Show, speed: float = 1.0, stream_scale: float = 0.5) -> tuple[SimFleet, list[str]]:
    """Vehicles on the show's slots, each writing to its own free GCS port (as PX4 SITL does), and
    the MAVSDK URL that listens there."""
    base = free_port_block(show.drones)
    sim = SimFleet(
        show.drones,
        remote_ports=[base + i for i in range(show.drones)],
        speed=speed,
        stream_scale=stream_scale,
        **placement_for_show(show),
    )
    return sim, listen_urls(base, show.drones)
