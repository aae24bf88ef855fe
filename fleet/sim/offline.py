"""Fly a planned show through the 6-DOF dynamics without MAVLink: the paper's "DynamicSim".

Every vehicle gets the setpoints the GCS would stream (position, velocity and acceleration
feed-forward at ``control_hz``), so the tracking error measured here is the one the real
controller would see, without sockets or clocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleet.clock import Leg
from fleet.frames import ned_to_show, show_to_ned
from fleet.sim.dynamics import Quadrotors
from fleet.vehicle_params import flown_velocity_limits
from planner.sampling import min_spacing
from planner.show import Show


@dataclass(frozen=True)
class OfflineFlight:
    rms_error_m: np.ndarray  # (N,) per show slot flown
    max_error_m: np.ndarray
    min_separation_m: float  # between airborne drones (above 0.5 m), sampled at 5 Hz
    sim_seconds: float
    final_pos_m: np.ndarray  # (N, 3) show frame, where each drone ended


def fly_offline(
    show: Show,
    leg: Leg | None = None,
    control_hz: float = 50.0,
    physics_hz: float = 250.0,
    wind_ned_mps=(0.0, 0.0, 0.0),
) -> OfflineFlight:
    """Fly ``leg`` (default: the show as planned) from the show's ground slots until it ends."""
    h = show.frame.heading_deg
    leg = leg or Leg(show.trajectory)
    slots = list(range(show.drones)) if leg.slot_rows is None else leg.slot_rows.tolist()
    n = len(slots)
    q = Quadrotors(n, rate_hz=physics_hz)
    q.pos[:] = show_to_ned(show.slots_m[slots], h)
    q.armed[:] = True
    q.vel_limit[:] = flown_velocity_limits(show.limits)
    q.wind[:] = wind_ned_mps
    steps = max(1, round(physics_hz / control_hz))
    end_s = leg.start_s + leg.trajectory.duration_s if leg.kind != "show" else show.duration_s
    times = np.arange(0.0, end_s, 1.0 / control_hz)
    sq_sum, worst, closest = np.zeros(n), np.zeros(n), np.inf
    for k, t in enumerate(times):
        pos, vel, acc = leg.kinematics(t, slots)
        q.sp_pos[:], q.sp_vel[:], q.sp_acc[:] = show_to_ned(pos, h), show_to_ned(vel, h), show_to_ned(acc, h)
        q.step(steps)
        err = np.linalg.norm(q.pos - show_to_ned(leg.kinematics(t + steps / physics_hz, slots)[0], h), axis=1)
        sq_sum += err**2
        np.maximum(worst, err, out=worst)
        if k % round(control_hz / 5) == 0:  # flown separation at 5 Hz
            airborne = q.pos[:, 2] < -0.5
            closest = min(closest, min_spacing(q.pos[airborne]))
    final = ned_to_show(q.pos, h)
    return OfflineFlight(np.sqrt(sq_sum / max(len(times), 1)), worst, closest, float(end_s), final)
