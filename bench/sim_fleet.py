"""The simulator in real time: N PX4-like vehicles, CPU per vehicle and real-time factor.

    .venv/bin/python bench/sim_fleet.py [--json] [--drones 10 50 100 200] [--seconds 10] [--stream-scale 1.0]
        [--speed 1.0 ...]

A listener plays the GCS (one heartbeat to each vehicle, then it just drains telemetry), so the
vehicles stream what PX4 streams on its API link (scaled by --stream-scale). ``--speed`` runs the
simulator slower than real time (``dls fly --sim --time-scale``): its cost should shrink with it.
"""

from __future__ import annotations

import argparse
import json
import selectors
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

from fleet.sim.px4 import SimFleet


def run(n: int, seconds: float, scale: float, speed: float = 1.0) -> dict:
    sim = SimFleet(n, stream_scale=scale, speed=speed)
    sel = selectors.DefaultSelector()
    socks = []
    hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav.MAVLink(None, 245, 190))
    for _, port in sim.endpoints:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        s.sendto(hb, ("127.0.0.1", port))
        sel.register(s, selectors.EVENT_READ)
        socks.append(s)
    cpu0, wall0 = time.process_time(), time.monotonic()
    sim.start()
    packets = 0
    while time.monotonic() - wall0 < seconds:
        for key, _ in sel.select(0.05):
            while True:
                try:
                    key.fileobj.recv(65535)
                    packets += 1
                except BlockingIOError:
                    break
    sim_s = sim.now()
    wall = time.monotonic() - wall0
    cpu = time.process_time() - cpu0
    sim.stop()
    for s in socks:
        s.close()
    return {
        "vehicles": n,
        "stream_scale": scale,
        "speed": speed,
        "realtime_factor": round(sim_s / wall / speed, 3),
        "cpu_pct_per_vehicle": round(100 * cpu / wall / n, 2),
        "msgs_per_s_per_vehicle": round(packets / wall / n, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--drones", type=int, nargs="+", default=[10, 50, 100, 200])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--stream-scale", type=float, default=1.0)
    parser.add_argument("--speed", type=float, nargs="+", default=[1.0], help="sim seconds per real second")
    args = parser.parse_args()
    rows = [run(n, args.seconds, args.stream_scale, speed) for n in args.drones for speed in args.speed]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(
        f"{'vehicles':>8} {'stream x':>8} {'speed':>5} {'real-time factor':>16} {'CPU %/vehicle':>13} "
        f"{'msgs/s/vehicle':>14}"
    )
    for r in rows:
        print(
            f"{r['vehicles']:>8} {r['stream_scale']:>8} {r['speed']:>5} {r['realtime_factor']:>16} "
            f"{r['cpu_pct_per_vehicle']:>13} {r['msgs_per_s_per_vehicle']:>14}"
        )


if __name__ == "__main__":
    main()
