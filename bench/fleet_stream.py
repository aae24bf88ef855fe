"""GCS cost of streaming a show: N simulated drones (simulator in another process) through MAVSDK.

    .venv/bin/python bench/fleet_stream.py [--json] [--drones 10 50 100 200] [--seconds 20]
        [--client script|console] [--both] [--lights actuator|led-control|none ...]

Per N: GCS CPU per drone (this process and its GCS workers; not the simulator), achieved setpoint rate,
p50/p99 setpoint interval. Target: 200 drones at 20 Hz, p99 <= 60 ms, <= 0.5 % of a core per drone.
With ``--client script`` the fleet serves its control socket and a client in another process
reads the events and asks for the whole snapshot 10 times a second; with ``--client console`` the
operator's console runs there instead (Textual, headless, 160x48, its own refresh rate, moving
between the inventory, the map and the fence view every 2 s) and reports its own CPU. The show fades
red to blue between its two rings; ``--lights`` names the channels to compare (interleaved, per
size), with the most light commands a drone got in a second and the share of flown colours
(PX4's reported outputs, actuator lights) within 4/255 of the plan after one frame.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from fleet.lights import KINDS, Lights, colour_summary, max_per_second
from fleet.service import FleetService
from gcs.fly import SimProcess, open_fleet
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
color = "#ff2040"
[[formation]]
kind = "shape"
shape = "ring"
size_m = {size2}
center_m = [0, 0, {z}]
hold_s = {hold}
color = "#2040ff"
"""


#: Bubble radius for the streaming figures (None: the fleet's default).
BUBBLE_M = None

#: The attached client: events as they come, the snapshot at 10 Hz; prints how many it read.
CLIENT = """
import asyncio, sys
from fleet.client import FleetClient

async def main():
    async with await FleetClient.open(sys.argv[1]) as fleet:
        async def events():
            async for _ in fleet.events():
                pass
        asyncio.create_task(events())
        while True:
            await fleet.snapshot()
            await asyncio.sleep(0.1)

asyncio.run(main())
"""


#: The operator's console attached, headless: its own CPU share over the seconds given.
CONSOLE = """
import asyncio, sys, time
from gcs.console.app import ConsoleApp

async def main(path, seconds):
    app = ConsoleApp(path)
    async with app.run_test(size=(160, 48)):
        while not app.model.attached:
            await asyncio.sleep(0.1)
        c0, w0, k = time.process_time(), time.monotonic(), 0
        while time.monotonic() - w0 < seconds:
            app.action_tab(("inventory", "map", "fences")[k % 3])
            k += 1
            await asyncio.sleep(2.0)
        cpu = 100 * (time.process_time() - c0) / (time.monotonic() - w0)
        print(f"{cpu:.1f} {len(app.model.rows)}", flush=True)

asyncio.run(main(sys.argv[1], float(sys.argv[2])))
"""


def cpu_s(pids: list[int]) -> float:
    """CPU seconds used so far by this process and the given ones (the GCS workers)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    total = r.ru_utime + r.ru_stime
    for pid in pids:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


async def stream(
    show, sim, seconds: float, workers: int | None, control: Path | None, lights: str, scale: float, kind: str | None
):
    fleet = open_fleet(
        show,
        sim.urls,
        20.0,
        workers,
        bubble_m=BUBBLE_M,
        lights=Lights().with_kind(lights),
        networks=sim.networks,
        time_scale=scale,
    )
    service, client = FleetService(fleet, show, control), None
    try:
        await service.open()
        await fleet.connect(timeout_s=60)
        await fleet.preflight()
        await fleet.start()
        service.set_phase("flying")
        if control is not None:
            code = CONSOLE if kind == "console" else CLIENT
            argv = [sys.executable, "-c", code, str(control), str(seconds)]
            client = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
        pids = [w.proc.pid for w in getattr(fleet, "workers", [])]
        c0, w0 = cpu_s(pids), time.monotonic()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(seconds)
        cpu, wall = cpu_s(pids) - c0, time.monotonic() - w0
        ui = None
        if kind == "console":
            out, _ = await asyncio.get_running_loop().run_in_executor(None, lambda: client.communicate(timeout=60))
            ui = float(out.split()[0]) if out.strip() else None
        fleet.abort()
        await task
        record = await fleet.finish(120)
        return record, cpu, wall, max(1, len(pids)), ui
    finally:
        if client is not None:
            client.kill()
            client.wait()
        await service.close()
        await fleet.close()


def run(
    n: int,
    seconds: float,
    workers: int | None = None,
    stream_scale: float = 0.5,
    client: str | None = None,
    lights: str = "actuator",
    scale: float = 1.0,
) -> dict:
    size = max(20.0, 2.6 * np.sqrt(n) * 3)
    text = SPEC.format(n=n, size=size, size2=size * 1.15, z=size * 0.6 + 12, hold=seconds / 4)
    spec = parse_spec(text, Path("bench.toml"))
    show = plan_show(spec)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.dls"
        path.write_bytes(showfile.dumps(show))
        sim = SimProcess(path, n, stream_scale=stream_scale, argv=["--speed", str(scale)])
        try:
            control = Path(tmp) / "control.sock" if client else None
            record, cpu, wall, processes, ui = asyncio.run(
                stream(show, sim, seconds, workers, control, lights, scale, client)
            )
        finally:
            sim.stop()
    gaps = np.concatenate([np.diff(v) for v in record.send_times.values() if len(v) > 2])
    rates = [len(v) / (v[-1] - v[0]) for v in record.send_times.values() if len(v) > 2]
    colours = colour_summary(record.colours)
    return {
        "drones": n,
        "networks": len(set(sim.networks)),
        "time_scale": scale,
        "lights": lights,
        "light_cmds_per_s_max": max((max_per_second(t) for t in record.light_times.values()), default=0),
        "light_cmds_per_s_mean": round(record.leds_sent / n / (seconds * scale), 2),  # per show second
        "colour_share": None if colours["share_within"] is None else round(100 * colours["share_within"], 2),
        "lights_deferred_ticks": record.lights_deferred,
        "client": client,
        "console_cpu_pct": ui,
        "gcs_processes": processes,
        "gcs_cpu_pct_per_drone": round(100 * cpu / wall / n, 3),
        "gcs_cpu_pct_total": round(100 * cpu / wall, 1),
        "rate_hz_min": round(float(min(rates)), 2),
        "interval_p50_ms": round(float(np.percentile(gaps, 50)) * 1000, 1),
        "interval_p99_ms": round(float(np.percentile(gaps, 99)) * 1000, 1),
        "alerts": len(record.alerts),
        "alert_kinds": dict(Counter(a.kind for a in record.alerts)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--drones", type=int, nargs="+", default=[10, 50, 100, 200])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--workers", type=int, help="GCS worker processes (default: one per 50 drones, none up to 50)")
    parser.add_argument(
        "--stream-scale", type=float, default=0.5, help="simulated telemetry rates, as a fraction of PX4's"
    )
    parser.add_argument(
        "--client",
        choices=("script", "console"),
        help="attached to the control socket: a script reading at 10 Hz, or the operator's console",
    )
    parser.add_argument("--both", action="store_true", help="each size without and with the client, interleaved")
    parser.add_argument("--lights", nargs="+", choices=KINDS, default=["actuator"], help="light channels to compare")
    parser.add_argument(
        "--time-scale", type=float, nargs="+", default=[1.0], help="show seconds per real second (simulator too)"
    )
    args = parser.parse_args()
    variants = [None, args.client or "script"] if args.both else [args.client]
    rows = [
        run(n, args.seconds, args.workers, args.stream_scale, c, kind, scale)
        for n in args.drones
        for scale in args.time_scale
        for c in variants
        for kind in args.lights
    ]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(
        f"{'drones':>6} {'nets':>4} {'scale':>5} {'lights':>11} {'client':>6} {'GCS procs':>9} {'CPU %/drone':>11} {'CPU % total':>11} "
        f"{'min rate Hz':>11} {'p50 ms':>7} {'p99 ms':>7} {'alerts':>6} {'light/s max':>11} {'light/s mean':>12} "
        f"{'colours %':>9} {'UI %':>5}"
    )
    for r in rows:
        print(
            f"{r['drones']:>6} {r['networks']:>4} {r['time_scale']:>5} {r['lights']:>11} {r['client'] or 'no':>6} {r['gcs_processes']:>9} "
            f"{r['gcs_cpu_pct_per_drone']:>11} {r['gcs_cpu_pct_total']:>11} {r['rate_hz_min']:>11} "
            f"{r['interval_p50_ms']:>7} {r['interval_p99_ms']:>7} {r['alerts']:>6} {r['light_cmds_per_s_max']:>11} "
            f"{r['light_cmds_per_s_mean']:>12} {'-' if r['colour_share'] is None else r['colour_share']:>9} "
            f"{'-' if r['console_cpu_pct'] is None else r['console_cpu_pct']:>5}"
        )


if __name__ == "__main__":
    main()
