"""How well PX4 flew our setpoints, and how much of the error was its own estimate: from its ULog.

    .venv/bin/pip install -e '.[sitl]'      # pyulog
    .venv/bin/python bench/px4_log.py LOG.ulg [LOG.ulg ...] [--window-s 2]

A GCS sees only PX4's estimate, so a flight report's tracking error is estimate against setpoint.
PX4 SITL logs its simulator's truth beside the estimate (vehicle_*_position_groundtruth), which
splits the error, while in OFFBOARD, into what the controller left (estimate - setpoint) and what
the estimator got wrong (truth - estimate, in position and velocity). The truth is taken through
the global positions, so the two local frames' origins do not count as error. SITL logs are under
build/px4_sitl_default/instN/log/.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

EARTH_RADIUS_M = 6371000.0


def _topic(log, name: str) -> dict[str, np.ndarray]:
    for d in log.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    raise SystemExit(f"{log.file_name}: no {name} in this log; log it (SDLOG_PROFILE) or fly SITL")


def _at(data: dict, t_us: np.ndarray, *fields: str) -> np.ndarray:
    """``fields`` of a topic interpolated to the instants ``t_us``: (len(t_us), len(fields))."""
    return np.column_stack([np.interp(t_us, data["timestamp"], data[f]) for f in fields])


def errors(path: Path) -> dict[str, np.ndarray]:
    """Per estimate sample in OFFBOARD: seconds from the first, and the three errors (m) and the
    velocity estimate's error (m/s)."""
    from pyulog import ULog

    log = ULog(str(path))
    est, sp = _topic(log, "vehicle_local_position"), _topic(log, "trajectory_setpoint")
    truth, glob = _topic(log, "vehicle_global_position_groundtruth"), _topic(log, "vehicle_global_position")
    truth_v = _topic(log, "vehicle_local_position_groundtruth")
    mode = _topic(log, "vehicle_control_mode")
    t = est["timestamp"]
    offboard = np.interp(t, mode["timestamp"], mode["flag_control_offboard_enabled"].astype(float)) > 0.5
    t = t[offboard & (t >= sp["timestamp"][0])]
    if not len(t):
        raise SystemExit(f"{path}: never flew in OFFBOARD")
    pos = _at(est, t, "x", "y", "z")
    lat, lon, alt = _at(glob, t, "lat", "lon", "alt").T
    t_lat, t_lon, t_alt = _at(truth, t, "lat", "lon", "alt").T
    north = np.radians(t_lat - lat) * EARTH_RADIUS_M
    east = np.radians(t_lon - lon) * EARTH_RADIUS_M * math.cos(math.radians(float(lat.mean())))
    true_pos = pos + np.column_stack([north, east, -(t_alt - alt)])  # the truth in the estimate's frame
    setpoint = _at(sp, t, "position[0]", "position[1]", "position[2]")
    vel_err = _at(est, t, "vx", "vy", "vz") - _at(truth_v, t, "vx", "vy", "vz")
    return {
        "t_s": (t - t[0]) / 1e6,
        "estimate_setpoint_m": np.linalg.norm(pos - setpoint, axis=1),
        "truth_estimate_m": np.linalg.norm(true_pos - pos, axis=1),
        "truth_setpoint_m": np.linalg.norm(true_pos - setpoint, axis=1),
        "velocity_estimate_mps": np.linalg.norm(vel_err, axis=1),
    }


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--window-s", type=float, default=0.0, help="also print RMS per window this long")
    args = ap.parse_args()
    names = ("estimate_setpoint_m", "truth_estimate_m", "truth_setpoint_m", "velocity_estimate_mps")
    widths = (19, 18, 18, 23)
    print("RMS in OFFBOARD: estimate-setpoint m  truth-estimate m  truth-setpoint m  velocity estimate m/s")
    for path in args.logs:
        e = errors(path)
        print(path)
        windows = np.arange(0.0, e["t_s"][-1], args.window_s) if args.window_s > 0 else []
        for label, k in [("  whole flight", slice(None))] + [
            (f"  {a:6.1f} s", (e["t_s"] >= a) & (e["t_s"] < a + args.window_s)) for a in windows
        ]:
            print(f"{label:<16}" + "".join(f"{_rms(e[n][k]):>{w}.2f}" for n, w in zip(names, widths)))


if __name__ == "__main__":
    main()
