"""The paper's DynamicSim: a planned show flown through the 6-DOF dynamics, no MAVLink.

    .venv/bin/python bench/sim_offline.py [--json] [--scenario car]

Prints wall time beside the paper's (1,008-drone car: 1,024.81 s; target <= 20 s) and the
tracking error per drone.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from fleet.sim.offline import fly_offline
from planner.show import plan_show
from planner.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
PAPER_DYNAMIC_SIM_S = {
    "numbers": 33.85,
    "letters": 45.15,
    "shapes": 65.02,
    "butterfly": 67.11,
    "worldcup": 395.48,
    "car": 1024.81,
    "picture": 1614.51,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--scenario", nargs="+", default=["letters", "car"])
    args = parser.parse_args()
    rows = []
    for name in args.scenario:
        show = plan_show(load_spec(ROOT / "configs" / "shows" / f"{name}.toml"))
        t0 = time.perf_counter()
        flight = fly_offline(show, physics_hz=200.0)
        wall = time.perf_counter() - t0
        rows.append(
            {
                "scenario": name,
                "drones": show.drones,
                "show_s": round(show.duration_s, 1),
                "wall_s": round(wall, 2),
                "paper_s": PAPER_DYNAMIC_SIM_S[name],
                "speedup": round(PAPER_DYNAMIC_SIM_S[name] / wall, 1),
                "rms_error_max_m": round(float(flight.rms_error_m.max()), 3),
                "rms_error_mean_m": round(float(flight.rms_error_m.mean()), 3),
                "max_error_m": round(float(flight.max_error_m.max()), 3),
                "min_flown_separation_m": round(flight.min_separation_m, 3),
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(
        f"{'scenario':<10} {'drones':>6} {'show s':>7} {'wall s':>7} {'paper s':>8} {'x faster':>8} {'rms max':>8} {'rms mean':>8} {'max err':>8} {'min sep':>8}"
    )
    for r in rows:
        print(
            f"{r['scenario']:<10} {r['drones']:>6} {r['show_s']:>7} {r['wall_s']:>7} {r['paper_s']:>8} {r['speedup']:>8} "
            f"{r['rms_error_max_m']:>8} {r['rms_error_mean_m']:>8} {r['max_error_m']:>8} {r['min_flown_separation_m']:>8}"
        )


if __name__ == "__main__":
    main()
