"""A simulated fleet standing on a show's ground slots, for flying a show without drones."""

from __future__ import annotations

import numpy as np

from fleet.frames import show_to_ned
from fleet.networks import DroneId, sim_ids
from fleet.ports import free_port_block, listen_urls
from fleet.sim.px4 import SimFleet
from planner.ground import spare_spots
from planner.show import Show


def placement_for_show(show: Show, spares: int = 0) -> dict:
    """SimFleet keywords that stand one vehicle on each of the show's ground slots (and ``spares``
    more on the spare spots beside them), with the simulator's origin at the show's."""
    spots = np.vstack([show.slots_m, spare_spots(show.slots_m, spares)])
    return {"origin": show.frame.origin, "homes_ned_m": show_to_ned(spots, show.frame.heading_deg)}


def fleet_for_show(
    show: Show,
    speed: float = 1.0,
    stream_scale: float = 0.5,
    spares: int = 0,
    ids: list[DroneId] | None = None,
    gps: str = "rtk",
) -> tuple[SimFleet, list[str]]:
    """Vehicles on the show's slots (and spares beside them), each writing to its own free GCS
    port (as PX4 SITL does), and the MAVSDK URL that listens there. ``ids``: each vehicle's
    network and system id (default: fleet/networks.py's sim_ids)."""
    n = show.drones + spares
    base = free_port_block(n)
    sim = SimFleet(
        n,
        remote_ports=[base + i for i in range(n)],
        speed=speed,
        stream_scale=stream_scale,
        sysids=[d.sysid for d in (ids or sim_ids(n))],
        gps=gps,
        **placement_for_show(show, spares),
    )
    return sim, listen_urls(base, n)
