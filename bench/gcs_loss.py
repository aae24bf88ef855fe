"""Losing the GCS mid-show: PX4's offboard-loss action Land against Hold, flown in the simulator.

    .venv/bin/python bench/gcs_loss.py [--json] [--show numbers] [--at 13,18,28]

The digits show is flown through MAVSDK; at each moment the GCS stops streaming (as if it died),
PX4's failsafe acts after COM_OF_LOSS_T, and the vehicles are watched for 12 s: the closest pair
of airborne drones from the cut on, and the closest pair on the ground (for Land: where they
came down). Hold keeps every drone in the air near its path, so a GCS started again can bring them
down on a certified path (``dls fly --recover``); Land cannot be undone.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial.distance import pdist

from fleet import session
from fleet.show_runner import Fleet
from fleet.simulated import fleet_for_show
from planner.show import plan_show
from planner.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
ACTIONS = {"land": 4, "hold": 5}


def cut_at(show, action: str, t_cut: float, settle_s: float = 10.0, limit_s: float = 90.0) -> dict:
    sim, urls = fleet_for_show(show)
    sim.start()
    session.SHOW_PARAMS_INT["COM_OBL_RC_ACT"] = ACTIONS[action]

    async def main():
        fleet = Fleet(show, urls)
        await fleet.connect()
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + t_cut)
        fleet.abort()
        await task
        # The GCS dies: its MAVSDK instance goes too (while it lives, MAVSDK's offboard plugin
        # repeats the last setpoint by itself, so PX4 would never see the loss).
        await fleet.close()
        # Watch until every drone is down (Land) or has stood still for settle_s (Hold).
        closest, pair, cut, still_since = np.inf, None, time.monotonic(), None
        while time.monotonic() < cut + limit_s:
            with sim.lock:
                pos, speed = sim.dyn.pos.copy(), float(np.abs(sim.dyn.vel).max())
            up = np.flatnonzero(pos[:, 2] < -0.5)
            if len(up) > 1:
                d = pdist(pos[up])
                if d.min() < closest:
                    i, j = np.triu_indices(len(up), 1)
                    closest, pair = float(d.min()), (int(up[i[d.argmin()]]) + 1, int(up[j[d.argmin()]]) + 1)
            still_since = (still_since or time.monotonic()) if speed < 0.05 else None
            if not len(up) or still_since and time.monotonic() - still_since > settle_s:
                break
            await asyncio.sleep(0.05)
        with sim.lock:
            pos = sim.dyn.pos.copy()
        down = pos[:, 2] > -0.3
        ground = float(pdist(pos[down, :2]).min()) if down.sum() > 1 else float("nan")
        modes = sorted({v.mode_name for v in sim.vehicles})
        return {
            "action": action,
            "t_cut_s": t_cut,
            "min_airborne_m": round(closest, 2),
            "closest_pair": pair,
            "ground_spacing_m": round(ground, 2),
            "airborne": int((~down).sum()),
            "modes": modes,
        }

    try:
        return asyncio.run(main())
    finally:
        sim.stop()
        session.SHOW_PARAMS_INT["COM_OBL_RC_ACT"] = 4


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--show", default="numbers")
    parser.add_argument("--at", default="13,18,28", help="show times of the cut, seconds")
    args = parser.parse_args()
    show = plan_show(load_spec(ROOT / "configs" / "shows" / f"{args.show}.toml"))
    rows = [cut_at(show, action, float(t)) for t in args.at.split(",") for action in ACTIONS]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{args.show}: separation {show.limits.min_separation_m:g} m")
    print(f"{'action':<6} {'cut at s':>8} {'min airborne m':>15} {'ground spacing m':>17} {'airborne':>9}  modes")
    for r in rows:
        print(
            f"{r['action']:<6} {r['t_cut_s']:>8.1f} {r['min_airborne_m']:>15.2f} {r['ground_spacing_m']:>17.2f} "
            f"{r['airborne']:>9}  {', '.join(r['modes'])}"
        )


if __name__ == "__main__":
    main()
