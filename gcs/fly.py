"""``dls fly`` and the demo's flight: simulated drones in another process, or real ones."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fleet.alerts import Alert
from fleet.commands import FAULTS
from fleet.lights import Lights
from fleet.networks import MAX_IDS_PER_NETWORK, DroneId, number_ranges, sim_ids
from fleet.ports import free_port_block, listen_urls
from fleet.protocol import PhaseChange
from fleet.service import FleetService
from fleet.shards import SESSIONS_PER_WORKER, ShardedFleet
from fleet.show_runner import Fleet
from fleet.vehicle_params import Envelope
from gcs.files import atomic_path
from gcs.flight_report import render_colours, render_report, summary
from planner.errors import InputError

#: Vehicles per simulator process: past about this many one Python process falls behind PX4's
#: telemetry rates (bench/sim_fleet.py).
VEHICLES_PER_PROCESS = 50
#: The control socket's name in the flight's folder.
CONTROL_SOCKET = "control.sock"


class SimProcess:
    """``dls sim --show SHOW`` in child processes (one per VEHICLES_PER_PROCESS vehicles, each a
    shard with its own system ids); vehicle i writes to GCS port ``base_port + i`` (by default a
    free block), as PX4 SITL does; the vehicles' own ports are read from their output."""

    def __init__(
        self,
        show_path: Path,
        drones: int,
        base_port: int = 0,
        stream_scale: float = 0.5,
        spares: int = 0,
        argv: list[str] = (),
    ) -> None:
        drones += spares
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
                    "--spares",
                    str(spares),
                    *argv,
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

    @property
    def networks(self) -> list[int]:
        """Each vehicle's network (SIM_IDS_PER_NETWORK vehicles a network)."""
        return [d.network for d in sim_ids(self.drones)]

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


@dataclass(frozen=True)
class ScriptedEvent:
    """``--event KIND[:SYSID]@T``: a command at clock time T (seconds after the show's start)."""

    kind: str  # pause | resume | abort | land | swap | keep, or a fault (fleet.commands.FAULTS)
    t_s: float
    sysid: int | None = None

    ONE_DRONE = ("land", "swap", "keep", *FAULTS)
    KINDS = ("pause", "resume", "abort", *ONE_DRONE)

    @classmethod
    def parse(cls, text: str) -> ScriptedEvent:
        m = re.fullmatch(r"([a-z]+)(?::(\d+))?@([0-9.]+)", text.strip())
        kind, sysid, when = (m.group(1), m.group(2), m.group(3)) if m else (None, None, None)
        if kind not in cls.KINDS or (kind in cls.ONE_DRONE) != (sysid is not None):
            raise InputError(
                f"--event {text}: give KIND@SECONDS with KIND one of pause, resume, abort, or KIND:SYSID@SECONDS "
                f"with KIND one of land, swap, keep or a fault to inject ({', '.join(FAULTS)}; e.g. --event "
                "pause@20 --event land:5@12 --event motor:7@20)"
            )
        try:
            t = float(when)
        except ValueError:
            raise InputError(f"--event {text}: {when!r} is not a time in seconds after the start") from None
        return cls(kind, t, int(sysid) if sysid else None)

    def check(self, show, drones: list[int] | None = None) -> None:
        """The event must fall within the show and name a drone: one of ``drones`` (the numbers
        a simulated fleet has) when known, else any drone number (fleet/networks.py)."""
        if not 0 <= self.t_s <= show.duration_s:
            raise InputError(
                f"--event {self.kind}@{self.t_s:g}: the show lasts {show.duration_s:.1f} s; give a time within it"
            )
        if self.sysid is None:
            return
        if drones is not None and self.sysid not in drones:
            raise InputError(
                f"--event {self.kind}:{self.sysid}: the simulated drones are {number_ranges(drones)}; give one of them"
            )
        if not 1 <= DroneId.of(self.sysid).sysid <= MAX_IDS_PER_NETWORK:
            raise InputError(
                f"--event {self.kind}:{self.sysid}: not a drone number; give its system id (network 0) or "
                f"1000 x network + system id"
            )

    async def apply(self, fleet) -> None:
        if self.kind == "land":
            await fleet.land_one(self.sysid)
        elif self.kind == "swap":
            await fleet.swap(self.sysid)
        elif self.kind == "keep":
            await fleet.keep_hole(self.sysid)
        elif self.kind in FAULTS:
            await fleet.inject_failure(self.sysid, self.kind)
        elif self.kind == "abort":
            await fleet.abort_to_ground()
        else:
            await getattr(fleet, self.kind)()


def fly_show(
    show,
    show_path: Path,
    out_dir: Path,
    urls: list[str],
    sim: bool,
    rate_hz: float = 20.0,
    workers: int | None = None,
    events: list[ScriptedEvent] = (),
    recover: bool = False,
    envelope: Envelope | None = None,
    control: Path | None = None,
    wait: bool = False,
    bubble_m: float | None = None,
    spares: int = 0,
    auto_swap: bool = True,
    spares_aloft: bool = False,
    sim_argv: list[str] = (),
    lights: Lights | None = None,
    light_test: bool = False,
    networks: list[int] | None = None,
    time_scale: float = 1.0,
) -> int:
    """Fly ``show`` and write its report in ``out_dir``; clients command it through the control
    socket (default ``out_dir/control.sock``) while it flies. Drones past the show's count are
    spares (``spares`` more simulated ones with ``sim``, started with ``sim_argv`` more arguments)."""
    sim_argv = [*sim_argv, "--speed", str(time_scale)] if time_scale != 1.0 else list(sim_argv)
    proc = SimProcess(show_path, show.drones, spares=spares, argv=sim_argv) if sim else None
    flown: dict = {}  # the fleet, as soon as there is one: an interrupted flight is reported too
    try:
        urls, networks = (proc.urls, proc.networks) if proc else (urls, networks)
        with mavsdk_log_to(Path(out_dir) / "mavsdk.log"):
            plan = Flight(
                show,
                urls,
                rate_hz,
                workers,
                list(events),
                recover,
                envelope,
                bubble_m,
                auto_swap,
                lights,
                light_test,
                networks,
                time_scale,
                spares_aloft,
            )
            asyncio.run(plan.run(control or Path(out_dir) / CONTROL_SOCKET, wait, flown))
    finally:
        if proc:
            proc.stop()
        record = flown["fleet"].record if "fleet" in flown else None
        if record is not None and record.t_s:
            write_report(record, show, Path(out_dir))
    return 0


@contextmanager
def mavsdk_log_to(path: Path) -> Iterator[None]:
    """MAVSDK's C++ log (about a hundred lines a flight, "Armed by external command" per drone)
    goes to ``path``; our own messages still reach the terminal. MAVSDK writes to file
    descriptor 2, so that descriptor points at the log while Python's stderr keeps a copy of the
    terminal's."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stderr.flush()
    terminal = os.dup(2)
    with open(path, "ab") as log:
        os.dup2(log.fileno(), 2)
    saved, sys.stderr = sys.stderr, os.fdopen(os.dup(terminal), "w", buffering=1)
    try:
        yield
    finally:
        sys.stderr.flush()
        sys.stderr.close()
        os.dup2(terminal, 2)
        os.close(terminal)
        sys.stderr = saved


def write_report(record, show, out_dir: Path) -> None:
    report = summary(record, show)
    picture = render_report(record, show, out_dir / "flight.png")
    timeline = render_colours(record, show, out_dir / "lights.png")
    with atomic_path(out_dir / "flight.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2))
    tracks = out_dir / "tracks.npz" if record.t_s else None  # the tracks behind the figures
    if tracks is not None:
        with atomic_path(tracks) as tmp, tmp.open("wb") as out:
            np.savez_compressed(
                out, t_s=np.asarray(record.t_s), planned_m=np.stack(record.planned_m), flown_m=np.stack(record.flown_m)
            )
    print(
        f"{show.name}: flew {report['drones']} drones; tracking RMS max {report['tracking_rms_m']['max']:.2f} m, "
        f"min flown separation {report['min_flown_separation_m']:.2f} m, start skew {report['start_skew_s'] * 1000:.0f} ms, "
        f"setpoints {report['setpoint_rate_hz']:.1f} Hz"
    )
    colours = report["colours"]
    if colours["samples"]:
        print(
            f"lights: {100 * colours['share_within']:.2f} % of {colours['samples']} colour samples within "
            f"{colours['tolerance_levels']}/255 of the plan after one frame; at most "
            f"{report['light_commands_max_per_s']} light commands a second to a drone"
        )
    extra = "".join(f" {p}" for p in (timeline, tracks) if p)
    print(f"flight report: {picture} {out_dir / 'flight.json'}{extra}")


def open_fleet(
    show,
    urls: list[str],
    rate_hz: float,
    workers: int | None = None,
    envelope: Envelope | None = None,
    bubble_m: float | None = None,
    lights: Lights | None = None,
    networks: list[int] | None = None,
    time_scale: float = 1.0,
) -> Fleet | ShardedFleet:
    """One process for up to SESSIONS_PER_WORKER drones, else (or with ``workers``) worker processes."""
    if workers is None and len(urls) <= SESSIONS_PER_WORKER:
        return Fleet(show, urls, rate_hz, envelope, bubble_m, lights, networks, time_scale)
    return ShardedFleet(show, urls, rate_hz, workers, envelope, bubble_m, lights, networks, time_scale)


@dataclass
class Flight:
    """One flight as ``dls fly`` runs it: the fleet, its service, the console and Ctrl-C."""

    show: object
    urls: list[str]
    rate_hz: float
    workers: int | None
    events: list[ScriptedEvent]
    recover: bool = False
    envelope: Envelope | None = None
    bubble_m: float | None = None
    auto_swap: bool = True
    lights: Lights | None = None
    light_test: bool = False
    networks: list[int] | None = None
    time_scale: float = 1.0
    spares_aloft: bool = False

    async def run(self, control: Path | None, wait: bool = False, flown: dict | None = None):
        """Connect, preflight, start, stream; Ctrl-C once aborts to the ground on the certified way
        down, twice lands every drone where it is. Every end comes to ``finish``. With ``recover``
        the drones are already flying (a GCS lost mid-show): they are brought down instead. With
        ``wait`` a client of the control socket says when to connect, preflight and start."""
        show, urls = self.show, self.urls
        # A recovery is short and once: one process takes every link (Fleet.recover).
        if self.recover:
            fleet = Fleet(show, urls, self.rate_hz, self.envelope, self.bubble_m, self.lights, self.networks)
        else:
            fleet = open_fleet(
                show,
                urls,
                self.rate_hz,
                self.workers,
                self.envelope,
                self.bubble_m,
                self.lights,
                self.networks,
                self.time_scale,
            )
        if not self.auto_swap:
            fleet.auto_swap = False
        fleet.spares_aloft = self.spares_aloft
        if flown is not None:
            flown["fleet"] = fleet
        service = FleetService(fleet, show, control, wait=wait and not self.recover)
        service.on_event(render_event)
        loop = asyncio.get_running_loop()
        interrupts = 0

        def on_interrupt() -> None:
            nonlocal interrupts
            interrupts += 1
            if interrupts == 1:
                print("dls: abort: stopping on the plan, then down to the ground slots (Ctrl-C again lands in place)")
                loop.create_task(fleet.abort_to_ground())
            else:
                print("dls: landing every drone where it is")
                fleet.abort()

        await service.open()
        if control is not None:
            print(
                f"control socket: {control}"
                + (" (waiting for a client to connect, preflight and start)" if wait else "")
            )
        try:
            await service.step("connect", fleet.connect, "connecting", "connected", lambda: f"{len(urls)} drones")
            if self.recover:
                if not await fleet.recover():
                    print("dls: no drone is in the air; nothing to recover")
                    return fleet.record
                service.set_phase("flying", "bringing the drones in the air down")
            else:
                await service.step("preflight", fleet.preflight, "preflight", "ready", lambda: "every drone passed")
                if self.light_test:
                    for problem in await fleet.light_test():
                        print(f"  {problem}", flush=True)
                await service.step(
                    "start", fleet.start, "arming", "flying", lambda: f"{show.name}, {show.duration_s:.0f} s show"
                )
            loop.add_signal_handler(signal.SIGINT, on_interrupt)
            helper = loop.create_task(_scripted(fleet, self.events))
            try:
                await fleet.stream()
            finally:
                helper.cancel()
                service.set_phase("landing")
                await fleet.finish()
                service.set_phase("ended")
            return fleet.record
        finally:
            loop.remove_signal_handler(signal.SIGINT)
            await service.close()
            await fleet.close()


def render_event(event) -> None:
    """The console's line for an event (the flight report keeps them all)."""
    if isinstance(event, Alert):
        print(f"  alert: {event}", flush=True)
    elif isinstance(event, PhaseChange):
        print(f"  {event.phase}{': ' + event.detail if event.detail else ''}", flush=True)
    else:
        print(f"  {event.text}", flush=True)


async def _scripted(fleet, events: list[ScriptedEvent]) -> None:
    for event in sorted(events, key=lambda e: e.t_s):
        await fleet.clock.sleep(fleet.t0 + event.t_s - fleet.clock.now())
        await event.apply(fleet)
