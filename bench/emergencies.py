"""Ways out, flown: abort to the ground at 10 moments of each small paper show, and pause/resume.

    .venv/bin/python bench/emergencies.py [--json] [--moments N] [--shows numbers,letters,...]

Each abort is planned as ``dls fly`` plans it (stop on the plan, then the certified way down) and
flown through the 6-DOF dynamics (fleet/sim/offline.py, the simulator's vehicles without MAVLink)
from the show's start to the ground. Printed per abort: the planned way's certified minimum
distance, the minimum flown distance between airborne drones, the drones' spacing on the ground
after it, what landing in place (PX4's LAND, or its offboard-loss failsafe) would leave on the
ground (the closest pair's horizontal distance at the command), the time from the command until
all are down, and the planning time.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial.distance import pdist

from fleet import ways_out
from fleet.clock import Leg
from fleet.sim.offline import fly_offline
from planner.show import plan_show
from planner.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent


def abort_at(show, t_cmd: float) -> dict:
    leg = Leg(show.trajectory)
    t0 = time.perf_counter()
    paused, _ = ways_out.paused(leg, show, t_cmd)
    down, text = ways_out.way_down(paused, show, list(range(show.drones)), t_cmd)
    planning_s = time.perf_counter() - t0
    flight = fly_offline(show, down, physics_hz=200.0)
    at_cmd = show.trajectory.evaluate(t_cmd)
    airborne = at_cmd[:, 2] > 0.5
    in_place = float(pdist(at_cmd[airborne, :2]).min()) if airborne.sum() > 1 else float("nan")
    certified = float(text.split("certified ")[1].split(" m")[0])
    return {
        "t_cmd_s": round(t_cmd, 1),
        "certified_min_m": round(certified, 2),
        "flown_min_airborne_m": round(flight.min_separation_m, 2),
        "ground_spacing_m": round(float(pdist(flight.final_pos_m[:, :2]).min()), 2),
        "land_in_place_ground_m": round(in_place, 2),
        "command_to_landed_s": round(flight.sim_seconds - t_cmd, 1),
        "planning_s": round(planning_s, 3),
        "tracking_max_m": round(float(flight.max_error_m.max()), 2),
    }


def pause_resume(show, t_cmd: float, hold_s: float = 3.0) -> dict:
    leg = Leg(show.trajectory)
    paused, _ = ways_out.paused(leg, show, t_cmd)
    stop = paused.warp.ramps[-1]
    resumed, _ = ways_out.resumed(paused, show, stop.t1_s + hold_s)
    flight = fly_offline(show, resumed, physics_hz=200.0)
    return {
        "t_cmd_s": round(t_cmd, 1),
        "flown_min_airborne_m": round(flight.min_separation_m, 2),
        "tracking_max_m": round(float(flight.max_error_m.max()), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--moments", type=int, default=10)
    parser.add_argument("--shows", default="numbers,letters,shapes,butterfly")
    args = parser.parse_args()
    results = {}
    for name in args.shows.split(","):
        show = plan_show(load_spec(ROOT / "configs" / "shows" / f"{name}.toml"))
        moments = np.linspace(1.0, show.duration_s - 1.0, args.moments)
        results[name] = {
            "separation_m": show.limits.min_separation_m,
            "aborts": [abort_at(show, float(t)) for t in moments],
            "pause_resume": [pause_resume(show, float(t)) for t in moments[1::3]],
        }
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(
        f"{'show':<10} {'t cmd s':>7} {'cert m':>7} {'flown m':>8} {'ground m':>9} {'in place m':>11} "
        f"{'to landed s':>12} {'plan s':>7} {'track m':>8}"
    )
    for name, r in results.items():
        for a in r["aborts"]:
            print(
                f"{name:<10} {a['t_cmd_s']:>7.1f} {a['certified_min_m']:>7.2f} {a['flown_min_airborne_m']:>8.2f} "
                f"{a['ground_spacing_m']:>9.2f} {a['land_in_place_ground_m']:>11.2f} {a['command_to_landed_s']:>12.1f} "
                f"{a['planning_s']:>7.3f} {a['tracking_max_m']:>8.2f}"
            )
    print()
    print(
        f"{'show':<10} {'separation':>10} {'aborts':>6} {'under sep (plan)':>16} {'under sep (flown)':>17} "
        f"{'min flown m':>11} {'min in place m':>14} {'max plan s':>10} {'pause/resume min m':>18}"
    )
    for name, r in results.items():
        sep, aborts = r["separation_m"], r["aborts"]
        print(
            f"{name:<10} {sep:>10.2f} {len(aborts):>6} "
            f"{sum(a['certified_min_m'] < sep for a in aborts):>16} "
            f"{sum(min(a['flown_min_airborne_m'], a['ground_spacing_m']) < sep for a in aborts):>17} "
            f"{min(min(a['flown_min_airborne_m'], a['ground_spacing_m']) for a in aborts):>11.2f} "
            f"{np.nanmin([a['land_in_place_ground_m'] for a in aborts]):>14.2f} "
            f"{max(a['planning_s'] for a in aborts):>10.3f} "
            f"{min(p['flown_min_airborne_m'] for p in r['pause_resume']):>18.2f}"
        )


if __name__ == "__main__":
    main()
