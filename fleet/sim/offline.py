"""Fly a planned show through the 6-DOF dynamics without MAVLink: the paper's "DynamicSim".

Every vehicle gets the setpoints the GCS would stream (position, velocity and acceleration
feed-forward at ``control_hz``), so the tracking error measured here is the one the real
controller would see, without sockets or clocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fleet.frames import show_to_ned
from fleet.sim.dynamics import Quadrotors
from planner.show import Show


@dataclass(frozen=True)
class OfflineFlight:
    rms_error_m: np.ndarray  # (N,) per show slot
    max_error_m: np.ndarray
    min_separation_m: float
    sim_seconds: float


def fly_offline(
    show: Show, control_hz: float = 50.0, physics_hz: float = 250.0, wind_ned_mps=(0.0, 0.0, 0.0)
) -> OfflineFlight:
    h = show.frame.heading_deg
    q = Quadrotors(show.drones, rate_hz=physics_hz)
    q.pos[:] = show_to_ned(show.slots_m, h)
    q.armed[:] = True
    q.wind[:] = wind_ned_mps
    steps = max(1, round(physics_hz / control_hz))
    times = np.arange(0.0, show.duration_s, 1.0 / control_hz)
    sq_sum = np.zeros(show.drones)
    worst = np.zeros(show.drones)
    closest = np.inf
    for k, t in enumerate(times):
        traj = show.trajectory
        q.sp_pos[:] = show_to_ned(traj.evaluate(t), h)
        q.sp_vel[:] = show_to_ned(traj.evaluate(t, 1), h)
        q.sp_acc[:] = show_to_ned(traj.evaluate(t, 2), h)
        q.step(steps)
        err = np.linalg.norm(q.pos - show_to_ned(traj.evaluate(t + steps / physics_hz), h), axis=1)
        sq_sum += err**2
        np.maximum(worst, err, out=worst)
        if k % round(control_hz / 5) == 0:  # flown separation at 5 Hz
            airborne = q.pos[:, 2] < -0.5
            if airborne.sum() > 1:
                closest = min(closest, float(cKDTree(q.pos[airborne]).query(q.pos[airborne], k=2)[0][:, 1].min()))
    return OfflineFlight(np.sqrt(sq_sum / len(times)), worst, closest, float(show.duration_s))
