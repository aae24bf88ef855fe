"""``dls fly`` and the demo's flight: simulated drones in another process, or real ones."""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fleet.ports import free_port_block, listen_urls
from fleet.shards import SESSIONS_PER_WORKER, ShardedFleet
from fleet.show_runner import Fleet
from gcs.files import atomic_path
from gcs.flight_report import render_report, summary
from planner.errors import InputError

#: Vehicles per simulator process: past about this many one Python process falls behind PX4's
#: telemetry rates (bench/sim_fleet.py).
VEHICLES_PER_PROCESS = 50


class SimProcess:
    """``dls sim --show SHOW`` in child processes (one per VEHICLES_PER_PROCESS vehicles, each a
    shard with its own system ids); vehicle i writes to GCS port ``base_port + i`` (by default a
    free block), as PX4 SITL does; the vehicles' own ports are read from their output."""

    def __init__(self, show_path: Path, drones: int, base_port: int = 0, stream_scale: float = 0.5) -> None:
        count = max(1, -(-drones // VEHICLES_PER_PROCESS))
        self.base_port, self.drones = base_port or free_port_block(drones), drones
        # Errors go to files, not pipes: nobody reads a pipe during the show, and a full one
        # would block the simulator.
        self.errors = [tempfile.TemporaryFile("w+") for _ in range(count)]
        self.procs = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "gcs.cli",
                    "sim",
                    "--show",
                    str(show_path),
                    "--stream-scale",
                    str(stream_scale),
                    "--base-port",
                    str(self.base_port),
                    "--shard",
                    f"{k}/{count}",
                ],
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
            )
            for k, err in enumerate(self.errors, start=1)
        ]
        self.ports: list[int] = []
        for proc, err_file in zip(self.procs, self.errors):
            ports = self._read_ports(proc)
            if not ports:
                err_file.seek(0)
                err = err_file.read()
                self.stop()
                raise InputError(
                    f"the simulator did not start ({err.strip().splitlines()[-1] if err.strip() else 'no output'})"
                )
            self.ports += ports

    @staticmethod
    def _read_ports(proc: subprocess.Popen) -> list[int]:
        ports, end = [], time.monotonic() + 30
        for line in proc.stdout:
            m = re.match(r"vehicle \d+: udp 127\.0\.0\.1:(\d+)", line)
            if m:
                ports.append(int(m.group(1)))
            if line.startswith("running") or time.monotonic() > end:
                break
        return ports

    @property
    def urls(self) -> list[str]:
        return listen_urls(self.base_port, self.drones)

    def stop(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        for err in self.errors:
            err.close()


def fly_show(
    show, show_path: Path, out_dir: Path, urls: list[str], sim: bool, rate_hz: float = 20.0, workers: int | None = None
) -> int:
    proc = SimProcess(show_path, show.drones) if sim else None
    try:
        urls = proc.urls if proc else urls
        record = asyncio.run(_fly(show, urls, rate_hz, workers))
    finally:
        if proc:
            proc.stop()
    out_dir = Path(out_dir)
    report = summary(record, show)
    picture = render_report(record, show, out_dir / "flight.png")
    with atomic_path(out_dir / "flight.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2))
    print(
        f"{show.name}: flew {report['drones']} drones; tracking RMS max {report['tracking_rms_m']['max']:.2f} m, "
        f"min flown separation {report['min_flown_separation_m']:.2f} m, start skew {report['start_skew_s'] * 1000:.0f} ms, "
        f"setpoints {report['setpoint_rate_hz']:.1f} Hz"
    )
    print(f"flight report: {picture} {out_dir / 'flight.json'}")
    return 0


def open_fleet(show, urls: list[str], rate_hz: float, workers: int | None = None) -> Fleet | ShardedFleet:
    """One process for up to SESSIONS_PER_WORKER drones, else (or with ``workers``) worker processes."""
    if workers is None and len(urls) <= SESSIONS_PER_WORKER:
        return Fleet(show, urls, rate_hz)
    return ShardedFleet(show, urls, rate_hz, workers)


async def _fly(show, urls: list[str], rate_hz: float, workers: int | None = None):
    fleet = open_fleet(show, urls, rate_hz, workers)
    try:
        await fleet.connect()
        return await fleet.fly()
    finally:
        await fleet.close()
