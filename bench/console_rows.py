"""How the operator's console keeps up with a big fleet: N drones whose every row changes at each
refresh, drawn in the inventory, the map and the fence view (headless, 160x48), no service.

    .venv/bin/python bench/console_rows.py [--json] [--drones 200 500 1000] [--refreshes 20]

Per N and view: milliseconds to take in one snapshot and draw it (the console refreshes twice a
second, so 500 ms is the whole budget), and the share of a core that is at 2 Hz.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import time
from pathlib import Path

import numpy as np

from fleet.protocol import FenceLayers, Status
from fleet.show_runner import DroneState
from gcs.console.app import REFRESH_HZ, ConsoleApp
from gcs.console.model import ConsoleModel
from planner.geofence import Geofence


def states(n: int, t: float) -> list[DroneState]:
    """A ring of n drones turning, each a little off its plan, one in ten with a problem."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.1 * t
    r = max(20.0, 0.4 * n / (2 * np.pi))
    out = []
    for k in range(n):
        planned = (r * math.cos(a[k]), 0.0, 40.0 + r * math.sin(a[k]))
        pos = (planned[0] + 0.1 * math.sin(t + k), 0.05, planned[2] + 0.1 * math.cos(t + k))
        battery = 25.0 if k % 10 == 0 else 80.0 - t
        out.append(
            DroneState(k + 1, k, pos, True, "OFFBOARD", battery, True, 0.05, (255, k % 256, 0), 0.1 + 0.01 * (k % 7),
                       "show", planned, (1.0, 0.0, 0.5))
        )  # fmt: skip
    return out


def run(n: int, refreshes: int) -> dict:
    half = 80.0 + n / 10  # wider than the ring
    fence = Geofence(
        (np.array([[-half, -30.0], [half, -30.0], [half, 30.0], [-half, 30.0]]),),
        (True,),
        200.0,
    )

    async def main():
        app = ConsoleApp(Path("/nonexistent/control.sock"))
        out = {}
        async with app.run_test(size=(160, 48)) as pilot:
            app.workers.cancel_group(app, "attach")
            app.model = ConsoleModel(layers=FenceLayers(0.6, 2.0, 3.0, 0.3, fence))
            app.query_one("#map").model = app.model
            for tab in ("inventory", "map", "fences"):
                app.action_tab(tab)
                await pilot.pause()
                times = []
                for k in range(refreshes):
                    c0 = time.process_time()
                    app.model.update(Status("flying", "bench", n, float(k), 300.0, 0, 1), states(n, k * 0.5))
                    app.show_model()
                    await pilot.pause()  # Textual lays out and renders the changes
                    times.append(time.process_time() - c0)
                ms = 1000 * float(np.median(times))
                out[tab] = {"ms_per_refresh": round(ms, 1), "core_pct_at_refresh_hz": round(ms / 10 * REFRESH_HZ, 1)}
        return out

    return {"drones": n, **asyncio.run(main())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--drones", type=int, nargs="+", default=[200, 500, 1000])
    parser.add_argument("--refreshes", type=int, default=20)
    args = parser.parse_args()
    rows = [run(n, args.refreshes) for n in args.drones]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'drones':>6} {'view':>10} {'ms/refresh':>10} {'core % at 2 Hz':>14}")
    for r in rows:
        for tab in ("inventory", "map", "fences"):
            print(f"{r['drones']:>6} {tab:>10} {r[tab]['ms_per_refresh']:>10} {r[tab]['core_pct_at_refresh_hz']:>14}")


if __name__ == "__main__":
    main()
