"""GCS cost of streaming a show: N simulated drones (simulator in another process) through MAVSDK.

    .venv/bin/python bench/fleet_stream.py [--json] [--drones 10 50 100 200] [--seconds 20]

Per N: GCS CPU per drone (this process only, the simulator is a child), achieved setpoint rate,
p50/p99 setpoint interval. Target: 200 drones at 20 Hz, p99 <= 60 ms, <= 0.5 % of a core per drone.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from fleet.show_runner import Fleet
from gcs.fly import SimProcess
from planner import showfile
from planner.show import plan_show
from planner.spec import parse_spec

SPEC = """
[show]
name = "stream bench {n}"
[fleet]
drones = {n}
grid_spacing_m = 3.0
[limits]
min_separation_m = 1.5
[[formation]]
kind = "shape"
shape = "ring"
size_m = {size}
center_m = [0, 0, {z}]
hold_s = {hold}
"""


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


async def stream(show, urls, seconds: float):
    fleet = Fleet(show, urls, rate_hz=20.0)
    try:
        await fleet.connect(timeout_s=60)
        await fleet.preflight()
        await fleet.start()
        c0, w0 = cpu_s(), time.monotonic()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(seconds)
        fleet.abort()
        await task
        cpu, wall = cpu_s() - c0, time.monotonic() - w0
        await fleet.land_all()
        await fleet._wait_disarmed(120)
        return fleet.record, cpu, wall
    finally:
        await fleet.close()


def run(n: int, seconds: float) -> dict:
    size = max(20.0, 2.6 * np.sqrt(n) * 3)
    spec = parse_spec(SPEC.format(n=n, size=size, z=size / 2 + 12, hold=seconds), Path("bench.toml"))
    show = plan_show(spec)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.dls"
        path.write_bytes(showfile.dumps(show))
        sim = SimProcess(path, n)
        try:
            record, cpu, wall = asyncio.run(stream(show, sim.urls, seconds))
        finally:
            sim.stop()
    gaps = np.concatenate([np.diff(v) for v in record.send_times.values() if len(v) > 2])
    rates = [len(v) / (v[-1] - v[0]) for v in record.send_times.values() if len(v) > 2]
    return {"drones": n, "gcs_cpu_pct_per_drone": round(100 * cpu / wall / n, 3), "gcs_cpu_pct_total": round(100 * cpu / wall, 1),
            "rate_hz_min": round(float(min(rates)), 2), "interval_p50_ms": round(float(np.percentile(gaps, 50)) * 1000, 1),
            "interval_p99_ms": round(float(np.percentile(gaps, 99)) * 1000, 1), "alerts": len(record.alerts)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--drones", type=int, nargs="+", default=[10, 50, 100, 200])
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    rows = [run(n, args.seconds) for n in args.drones]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'drones':>6} {'CPU %/drone':>11} {'CPU % total':>11} {'min rate Hz':>11} {'p50 ms':>7} {'p99 ms':>7} {'alerts':>6}")
    for r in rows:
        print(f"{r['drones']:>6} {r['gcs_cpu_pct_per_drone']:>11} {r['gcs_cpu_pct_total']:>11} {r['rate_hz_min']:>11} "
              f"{r['interval_p50_ms']:>7} {r['interval_p99_ms']:>7} {r['alerts']:>6}")


if __name__ == "__main__":
    main()
