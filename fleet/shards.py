"""A fleet too big for one process: its MAVSDK sessions sharded over worker processes.

Each worker runs an ordinary ``Fleet`` over its share of the links (its own MAVSDK instances,
asyncio loop and streaming loop); this process keeps what must be global: the ground setup (one
optimal assignment of every drone to the show's slots), the synchronised start (one instant T on
CLOCK_MONOTONIC, which every process on the machine reads alike), the fleet snapshot and alerts,
the choice of spares for holes in any worker's slots, and the emergency commands, which it
forwards. ``ShardedFleet`` has the ``Fleet`` interface, so the GCS and scripts use either.
"""

from __future__ import annotations

import asyncio
import faulthandler
import logging
import multiprocessing
import threading
from dataclasses import replace

import numpy as np

from fleet import ways_out
from fleet.alerts import LINK_ALERT_S, Alert
from fleet.bubbles import bubble_radius_m
from fleet.clock import Leg, ShowClock
from fleet.commands import FleetCommands
from fleet.emergencies import ABORT_RETRY_S
from fleet.held_drones import END_LEAD_S, flown_on_m
from fleet.light_test import check_light_test, light_test_note
from fleet.lights import Lights
from fleet.networks import number_ranges
from fleet.planning import PlanningProcess
from fleet.show_runner import (
    GO_LEAD_S,
    DroneState,
    Fleet,
    FlightRecord,
    PreflightError,
    check_show,
    events_in_order,
    match_slots,
    refusal,
    spare_ready,
)
from fleet.stream_rate import RATE_WINDOW_S, StreamTooSlow, check_rate
from fleet.vehicle_params import Envelope
from planner.errors import InputError, SeparationError
from planner.show import Show

#: Sessions per worker process. MAVSDK 4 broadcasts each system's PING on every connection of
#: its instance, so one instance with N links sends N^2/5 pings a second (8,000 at 200 drones)
#: and every drone answers its share; shards of 50 cut that fourfold at 200 (bench/fleet_stream.py:
#: p99 65 ms and 292 alerts against 75-87 ms and 1,100+ in one or two processes, on 2 cores).
log = logging.getLogger(__name__)

SESSIONS_PER_WORKER = 50
#: How often a streaming worker sends its drones' state to the coordinator.
STATE_PERIOD_S = 0.5


def in_order(alerts: list[Alert]) -> list[Alert]:
    """Alerts from several processes in the order they were raised (those without a show time first)."""
    return sorted(alerts, key=lambda a: -1.0 if a.t_s is None else a.t_s)


def shard(items: list, count: int) -> list[list]:
    """``count`` contiguous, near-equal parts (system ids stay together)."""
    edges = np.linspace(0, len(items), count + 1).round().astype(int)
    return [items[a:b] for a, b in zip(edges[:-1], edges[1:])]


def shard_links(urls: list[str], networks: list[int], workers: int | None = None) -> list[tuple[list[str], int]]:
    """The links as (URLs, network) parts for worker processes, each within one network (a
    worker's one MAVSDK instance holds one id space): SESSIONS_PER_WORKER links a part, or
    ``workers`` parts shared out by the networks' sizes (at least one each)."""
    groups: dict[int, list[str]] = {}
    for url, network in zip(urls, networks):
        groups.setdefault(network, []).append(url)
    parts = []
    for network, links in groups.items():
        count = round(workers * len(links) / len(urls)) if workers else -(-len(links) // SESSIONS_PER_WORKER)
        parts += [(part, network) for part in shard(links, max(1, min(count, len(links))))]
    return parts


class _Worker:
    """This side of one worker: requests answered in order, state pushed while streaming."""

    def __init__(
        self,
        ctx,
        show: Show,
        urls: list[str],
        rate_hz: float,
        on_state,
        envelope=None,
        bubble_m=None,
        lights=None,
        network: int = 0,
        time_scale: float = 1.0,
    ) -> None:
        self.conn, child = ctx.Pipe()
        args = (child, show, urls, rate_hz, envelope, bubble_m, lights, network, time_scale)
        self.proc = ctx.Process(target=_serve, args=args, daemon=True)
        self.proc.start()
        child.close()
        self.urls, self.on_state = urls, on_state
        self.replies: asyncio.Queue = asyncio.Queue()
        # One request at a time: the worker answers in order, but a reply put in the queue can be
        # taken by a get() called after the one it woke (an abort's stop_exits got a refill's
        # keepouts, and the show hung with no way down).
        self._asking = asyncio.Lock()
        # A thread of its own that waits on the pipe: on the loop's shared executor (6 threads on
        # 2 cores) the reads of workers whose shows had ended held every thread, and the last
        # workers' states and replies were never read (a 21-worker show never ended).
        loop = asyncio.get_running_loop()
        self.reader = threading.Thread(target=self._read, args=(loop,), daemon=True)
        self.reader.start()

    def _read(self, loop: asyncio.AbstractEventLoop) -> None:
        while True:
            try:
                message = self.conn.recv()
            except (EOFError, OSError):
                message = None
            try:
                loop.call_soon_threadsafe(self._deliver, message)
            except RuntimeError:  # the loop is closed: nobody listens any more
                return
            if message is None:
                return

    def _deliver(self, message) -> None:
        if message is None:
            self.replies.put_nowait(("error", "the worker process ended"))
            self.on_state(self, None)
        elif message[0] == "state":
            self.on_state(self, message[1])
        else:
            self.replies.put_nowait(message)

    async def request(self, command: str, *args, timeout_s: float = 120.0):
        async with self._asking:
            self.conn.send((command, args))
            kind, payload = await asyncio.wait_for(self.replies.get(), timeout_s)
        if kind == "error":
            where = f"GCS worker for links {self.urls[0]} .. {self.urls[-1]}: {payload}"
            raise PreflightError(where) if command in ("connect", "check") else InputError(where)
        return payload

    def stop(self) -> None:
        try:
            self.conn.send(("close", ()))
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(10)
        if self.proc.is_alive():
            self.proc.kill()
        self.conn.close()


class ShardedFleet(FleetCommands):
    """``Fleet`` over ``workers`` processes (default: one per SESSIONS_PER_WORKER links)."""

    def __init__(
        self,
        show: Show,
        urls: list[str],
        rate_hz: float = 20.0,
        workers: int | None = None,
        envelope: Envelope | None = None,
        bubble_m: float | None = None,
        lights: Lights | None = None,
        networks: list[int] | None = None,
        time_scale: float = 1.0,
    ) -> None:
        self.show, self.urls, self.rate_hz, self.envelope = show, urls, rate_hz, envelope
        self.time_scale = time_scale
        self.bubble_m, self.lights = bubble_m, lights
        self.bubble_radius_m = bubble_radius_m(show.separation.min_distance_m) if bubble_m is None else bubble_m
        self.parts = shard_links(urls, list(networks) if networks is not None else [0] * len(urls), workers)
        self.count = len(self.parts)
        self.workers: list[_Worker] = []
        self.sysids: list[list[int]] = []  # per worker, in its session order
        self.clock = ShowClock(scale=time_scale)
        self.leg = Leg(show.trajectory)  # the coordinator plans every change of leg; workers fly it
        self.record = FlightRecord()
        self._states: dict[int, list[DroneState]] = {}
        self._alerts: dict[int, list[Alert]] = {}
        self._own_alerts: list[Alert] = []  # this process's (the spares it chose), beside the workers'
        self._streaming: set[int] = set()
        self._ended = asyncio.Event()
        self.auto_swap = True  # a hole in any worker's slots gets a spare from any worker
        self.spares_aloft = False  # as Fleet's: every worker's spares, certified against each other's
        self._wanted: set[int] = set()  # slots the operator asked a spare for (swap)
        self._vetoed: set[int] = set()  # slots the operator keeps empty (keep_hole)
        self._swapping = asyncio.Lock()
        self._pending: dict[int, int] = {}  # slot -> the spare sent to it, until a snapshot shows it there
        self._told: dict[int, str] = {}  # holes the operator has been told stay empty, and why
        self._refilling: asyncio.Task | None = None
        self._dead: set[int] = set()  # workers whose process ended
        self._ending = False  # the show's end is flown clear of drones taken out
        self._end_task: asyncio.Task | None = None  # (kept so that it is not collected)
        self._abort_task: asyncio.Task | None = None  # (likewise)
        self._aborting = asyncio.Lock()
        self._refused = False  # the last way down asked for was refused (planned again each second)
        self._retry_task: asyncio.Task | None = None
        self.planning = PlanningProcess()

    @property
    def t0(self) -> float | None:
        return self.clock.t0

    def _on_state(self, worker: _Worker, payload) -> None:
        """A worker's state pushed while it streams; None when its process ended."""
        if worker not in self.workers:
            return  # (closed: the fleet is done with it)
        k = self.workers.index(worker)
        if payload is None:
            # Its drones get no more setpoints (PX4's offboard-loss failsafe holds them where they
            # are): lost to this process, obstacles to an abort, and no spare is sent while one
            # cannot be certified against their ways.
            self._dead.add(k)
            payload = ([replace(s, role="lost") for s in self._states.get(k, [])], self._alerts.get(k, []), False)
            if k in self._streaming:
                t = self.clock.elapsed() if self.t0 is not None else None
                detail = f"the GCS worker for drones {number_ranges(self.sysids[k])} ended; they hold on PX4's failsafe"
                self._own_alerts.append(Alert("worker_lost", detail, t))
        states, alerts, streaming = payload
        asked = [a for a in alerts[len(self._alerts.get(k, [])) :] if a.kind == "abort_asked"]
        self._states[k] = states
        self._alerts[k] = alerts
        if asked and streaming and self.leg.kind == "show":  # a worker's safety layer wants every drone down
            self._abort_task = asyncio.get_running_loop().create_task(self.abort_to_ground())
        # Live, as in Fleet: every worker's and this process's, in the order they were raised.
        self.record.alerts = in_order([a for w in sorted(self._alerts) for a in self._alerts[w]] + self._own_alerts)
        # A refill for a hole a spare could take, or one not yet told to stay empty (not one
        # every push for a hole no spare can fill).
        if streaming and not self._ending and self.t0 is not None and self.leg.kind == "show":
            # As Fleet's: the show's return flown clear of drones taken out, planned here for all.
            end = self.show.return_tau_s
            out = any(s.role in ("held", "lost") for w in self._states.values() for s in w)
            if end is not None and out and self.leg.state(self.clock.elapsed())[0] >= end - END_LEAD_S:
                self._ending = True
                self._end_task = asyncio.get_running_loop().create_task(self._fly_the_end(end - END_LEAD_S))
        holes = self._holes() if streaming else []
        if (
            holes
            and (set(holes) - self._told.keys() or self._idle())
            and (self._refilling is None or self._refilling.done())
        ):
            self._refilling = asyncio.get_running_loop().create_task(self.refill())
        if not streaming:
            self._streaming.discard(k)
            if not self._streaming:
                self._ended.set()

    async def _all(self, command: str, *per_worker_args, timeout_s: float = 120.0):
        """``command`` to every worker still running, in order; their replies."""
        args = per_worker_args or [()] * len(self.workers)
        live = [(w, a) for k, (w, a) in enumerate(zip(self.workers, args)) if k not in self._dead]
        return await asyncio.gather(*(w.request(command, *a, timeout_s=timeout_s) for w, a in live))

    def _live(self) -> list[_Worker]:
        return [w for k, w in enumerate(self.workers) if k not in self._dead]

    async def connect(self, timeout_s: float = 20.0) -> None:
        self.planning.start()
        ctx = multiprocessing.get_context("spawn")  # MAVSDK runs threads: never fork it
        self.workers = [
            _Worker(
                ctx,
                self.show,
                part,
                self.rate_hz,
                self._on_state,
                self.envelope,
                self.bubble_m,
                self.lights,
                network,
                self.time_scale,
            )
            for part, network in self.parts
        ]
        self.sysids = await self._all("connect", *[(timeout_s,)] * len(self.workers), timeout_s=timeout_s + 60)

    async def preflight(self) -> None:
        sysids = [i for ids in self.sysids for i in ids]  # drones in one global order, worker by worker
        check_show(self.show, len(sysids))
        checks = await self._all("check")
        problems = [p for found, _, _ in checks for p in found]
        here = np.vstack([h for _, h, _ in checks])
        origins = np.vstack([o for _, _, o in checks])
        slot_of, more = match_slots(here, self.show.slots_m, sysids)
        offset = np.cumsum([0] + [len(ids) for ids in self.sysids])
        parts = [{g - a: j for g, j in slot_of.items() if a <= g < b} for a, b in zip(offset[:-1], offset[1:])]
        spares_before = np.cumsum([0] + [len(ids) - len(part) for ids, part in zip(self.sysids, parts)])
        await self._all(
            "slots",
            *[(part, origins[a:b], int(n)) for part, a, b, n in zip(parts, offset[:-1], offset[1:], spares_before)],
        )
        self.record.slot_of_drone = {sysids[g]: j for g, j in slot_of.items()}
        if problems + more:
            raise refusal(problems + more)

    async def start(self) -> None:
        """Every worker arms its drones and holds them on the first setpoint while they spool up,
        measuring its stream's rate; then one T for all, or, where a worker's stream fell short,
        none (every drone landed where it stands)."""
        self._streaming = set(range(len(self.workers)))
        self._ended.clear()
        if self.spares_aloft:  # worker by worker, each certified against those before
            aloft, mine = (), []
            for w in self._live():
                mine.append(await w.request("aloft", aloft))
                aloft += mine[-1]
            for w, own in zip(self._live(), mine):  # (their ways out keep clear of the others' too)
                await w.request("aloft_elsewhere", tuple(way for way in aloft if not any(way is o for o in own)))
        leads = await self._all("arm")
        await self.clock.sleep(max(max(leads), RATE_WINDOW_S))
        try:
            rates = [r for r in await self._all("rate") if r == r]  # (NaN: a stream too young to say)
            check_rate(min(rates, default=float("nan")), self.rate_hz, len(self.show.slots_m))
        except StreamTooSlow:
            self.abort()
            await self.finish()
            raise
        self.clock.start_in(GO_LEAD_S)
        await self._all("go", *[(self.t0,)] * len(self.workers))

    async def stream(self) -> None:
        """Until every worker's show has ended (or was aborted)."""
        await self._ended.wait()

    def snapshot(self) -> list[DroneState]:
        return [s for k in sorted(self._states) for s in self._states[k]]

    def abort(self) -> None:
        for w in self._live():
            w.conn.send(("abort", ()))

    async def _fly_leg(self, change: tuple[Leg, str] | None, t: float) -> bool:
        if change is None:
            return False
        self.leg, text = change
        self.record.events.append(f"t={t:.1f} s {text}")
        await self._all("leg", *[(self.leg,)] * len(self.workers))
        return True

    async def pause(self) -> bool:
        t = self.clock.elapsed()
        return self.t0 is not None and await self._fly_leg(ways_out.paused(self.leg, self.show, t), t)

    async def resume(self) -> bool:
        t = self.clock.elapsed()
        return self.t0 is not None and await self._fly_leg(ways_out.resumed(self.leg, self.show, t), t)

    async def _fly_the_end(self, from_tau_s: float) -> None:
        """As ``Fleet._fly_the_end``, for every worker's drones (``_end_clear_of``)."""
        states = self.snapshot()
        out = np.array([s.pos_show_m for s in states if s.role in ("held", "lost")]).reshape(-1, 3)
        rows = np.array(sorted(s.slot for s in states if s.slot is not None and s.role != "lost"), dtype=np.intp)
        await self._end_clear_of(self.clock.elapsed(), from_tau_s, out, rows)

    async def abort_to_ground(self, why: str = "abort") -> bool:
        """As ``Fleet.abort_to_ground``, planned here for every worker's drones at once (asked by
        the operator, or by a worker's safety layer: ``abort_asked``)."""
        async with self._aborting:  # one way down, however many ask for it at once
            return await self._abort_to_ground(why)

    async def _abort_to_ground(self, why: str) -> bool:
        if self.t0 is None or self.leg.kind == "abort":
            return False
        await self.pause()
        t = self.clock.elapsed()
        exiting_m, on_clock, aloft_m, aloft_apart_m = {}, set(), [np.empty((0, 3))], []
        # As Fleet.stop_exits, per worker, and where its spares aloft and held drones flying out stop
        # (they hover, and land after).
        for stops, clocked, called_off, aloft, apart in await self._all("stop_exits"):
            exiting_m.update(stops)
            on_clock |= clocked
            aloft_m.append(aloft)
            aloft_apart_m += [apart] if len(aloft) else []
            for sysid in called_off:
                self.record.events.append(
                    f"t={t:.1f} s land {sysid}: called off by the abort; it comes down with everyone"
                )
        # As Fleet's: drones whose link is lost, and those held off their plan, are obstacles.
        states = self.snapshot()
        slots = sorted(s.slot for s in states if s.slot is not None and s.slot not in on_clock and s.role != "lost")
        out = [s for s in states if s.role in ("lost", "held")]
        lost_m = np.array([s.pos_show_m for s in out]).reshape(-1, 3)
        reach_m = np.array([self._flown_on_m(s) if s.role == "lost" else 0.0 for s in out])
        try:
            change = await self.planning.run(
                ways_out.way_down,
                self.leg,
                self.show,
                slots,
                t + 0.2,
                lost_m,
                exiting_m,
                np.vstack(aloft_m),
                why,
                max(aloft_apart_m, default=None),
                reach_m,
            )
        except SeparationError as exc:
            if not self._refused:  # said once; planned again as the drones in the way move
                self._refused = True
                self.record.events.append(f"t={t:.1f} s {why}: no certified way down ({exc}); holding on the plan")
                detail = f"no certified way down ({exc}): every drone holds on the plan; land or wait"
                self._own_alerts.append(Alert("abort_blocked", detail, t))
                self._retry_task = asyncio.get_running_loop().create_task(self._retry_abort(why))
            return False
        self._refused = False
        return await self._fly_leg(change, t)

    def _flown_on_m(self, state: DroneState) -> float:
        """As ``Fleet._flown_on_m``, from its worker's last word on it (up to STATE_PERIOD_S old,
        and a dead worker's setpoints stopped at most that much later)."""
        return flown_on_m(state.vel_show_mps, min(state.link_age_s, LINK_ALERT_S) + STATE_PERIOD_S, self.show.limits)

    async def _retry_abort(self, why: str) -> None:
        """As ``Fleet._retry_abort``: a held drone landing (its worker tries it each second) or a
        lost one heard again may clear the way down."""
        while self._refused and self.leg.kind == "show" and self._streaming:
            await self.clock.sleep(ABORT_RETRY_S)
            await self.abort_to_ground(why)

    async def land_all(self) -> None:
        await self._all("land_all")

    async def hold_all(self) -> None:
        await self._all("hold_all")

    async def return_all(self) -> None:
        await self._all("return_all")

    def _worker_of(self, sysid: int) -> _Worker:
        for w, ids in zip(self.workers, self.sysids):
            if sysid in ids:
                return w
        raise InputError(f"no connected drone has system id {sysid}")

    async def light_test(self, sysids: list[int] | None = None) -> list[str]:
        """As ``Fleet.light_test``, every worker's chosen drones at once."""
        everyone = {i for ids in self.sysids for i in ids}
        check_light_test(sysids, everyone)
        per_worker = [([i for i in ids if i in sysids] if sysids else None,) for ids in self.sysids]
        chosen = [(w, a) for w, a in zip(self.workers, per_worker) if a[0] is None or a[0]]
        found = await asyncio.gather(*(w.request("light_test", *a) for w, a in chosen))
        problems = [p for part in found for p in part]
        self.record.events.append(light_test_note(len(sysids) if sysids else len(everyone), problems))
        return problems

    async def land_one(self, sysid: int) -> None:
        await self._worker_of(sysid).request("land_one", sysid)

    async def swap(self, sysid: int) -> bool:
        """As ``Fleet.swap``: the drone leaves on its way out (a lost one's slot is taken over at
        once) and a spare from any worker takes its slot. False if it cannot leave."""
        state = next((s for s in self.snapshot() if s.sysid == sysid), None)
        if state is not None and state.slot is not None:
            self._wanted.add(state.slot)
            self._vetoed.discard(state.slot)
        if state is not None and state.role == "lost":
            await self.refill()
            return True
        return await self._worker_of(sysid).request("land_one", sysid) is not False

    async def keep_hole(self, sysid: int) -> bool:
        """As ``Fleet.keep_hole``: no spare from any worker for this drone's slot; one sent but
        not yet set off is called off by its worker."""
        state = next((s for s in self.snapshot() if s.sysid == sysid), None)
        slot = None if state is None else state.slot if state.slot is not None else state.left_slot
        if slot is None:
            return False
        self._vetoed.add(slot)
        self._wanted.discard(slot)
        t = self.clock.elapsed() if self.t0 is not None else 0.0
        self.record.events.append(f"t={t:.1f} s keep slot {slot + 1} empty: no spare goes")
        spare = self._pending.get(slot) or next(
            (s.sysid for s in self.snapshot() if s.slot == slot and s.role == "joining"), None
        )
        if spare is not None:
            await self._worker_of(spare).request("call_off", slot)
        return True

    def _holes(self) -> list[int]:
        """Show slots nobody flies in good standing (as ``Fleet._holes``, from the merged
        snapshot), that a spare should take and none is on its way to."""
        if len(self._states) < len(self.workers) or self._dead:
            return []  # until every worker has said where its drones are, no slot looks empty
        states = self.snapshot()
        for j, sysid in list(self._pending.items()):  # a spare sent is on its way until its worker says so
            if any(s.sysid == sysid and (s.slot == j or s.role == "out") for s in states):
                del self._pending[j]
        flown = {s.slot for s in states if s.slot is not None and s.role != "lost"} | set(self._pending)
        return [j for j in range(self.show.drones) if j not in flown and self._wants_spare(j)]

    def _idle(self) -> list[DroneState]:
        """Spares ready to go (``spare_ready``) that none has been sent yet."""
        sent = set(self._pending.values())
        return [s for s in self.snapshot() if s.sysid not in sent and spare_ready(s)]

    async def refill(self) -> int:
        """As ``Fleet.refill``, over every worker: the holes and the idle spares from the merged
        snapshot, the optimal choice of spares here, and each way in planned and flown by the
        spare's own worker, certified against everyone's plan and every worker's ways out and in
        and columns of drones out of control. Returns how many spares were sent."""
        async with self._swapping:
            if self.t0 is None or self.leg.kind != "show":
                return 0
            t = self.clock.elapsed()
            tau, rate, _ = self.leg.state(t)
            holes = self._holes()
            if not holes or rate != 1.0:  # paused or slowing: spares go when the show runs again
                return 0
            idle = self._idle()
            spots = np.array([s.pos_show_m for s in idle]).reshape(-1, 3)

            async def send(r: int, j: int) -> bool:
                flier = self._worker_of(idle[r].sysid)
                # Asked again for each spare (the last one's way in is one), from the workers but
                # the spare's own, which adds its own keepouts.
                keepouts = [k for w, k in zip(self._live(), await self._all("keepouts")) if w is not flier]
                ways = tuple(way for found, _ in keepouts for way in found)
                columns = np.vstack([np.empty((0, 3)), *(c for _, c in keepouts)])
                if not await flier.request("send_spare", idle[r].sysid, j, t, (ways, columns)):
                    return False
                self._pending[j] = idle[r].sysid
                self._told.pop(j, None)
                await self._all("give_up_slot", *[(j,)] * len(self.workers))  # the hole's lost drone, if any
                return True

            return await self._send_in_turn(self._assign_spares(holes, spots, tau, t), send)

    def _raise(self, alert: Alert) -> None:
        self._own_alerts.append(alert)  # beside the workers' own, which they push

    async def _inject(self, sysid: int, fault: str) -> None:
        await self._worker_of(sysid).request("inject", sysid, fault)

    async def _kill(self, sysid: int) -> None:
        await self._worker_of(sysid).request("kill_one", sysid)

    async def finish(self, timeout_s: float = 60.0) -> FlightRecord:
        """Land everyone, wait until all are disarmed, and merge the workers' flight records."""
        records = await self._all("finish", *[(timeout_s,)] * len(self.workers), timeout_s=timeout_s + 120.0)
        events = self.record.events
        self.record = FlightRecord.merge(records)  # each worker's record holds its share of the slots
        self.record.events = events_in_order(events, self.record.events)  # this process's, and the workers'
        # And what the lost workers had raised, and this process itself.
        gone = [a for k in sorted(self._dead) for a in self._alerts.get(k, [])]
        self.record.alerts = in_order(self.record.alerts + gone + self._own_alerts)
        return self.record

    async def close(self) -> None:
        for w in self.workers:
            w.stop()
        self.workers = []
        self.planning.close()


def _serve(conn, show: Show, urls: list[str], rate_hz: float, *options) -> None:  # pragma: no cover
    faulthandler.enable()  # a crash in MAVSDK's native code says where, on the worker's stderr
    # The coordinator ends this worker as a daemon at its exit, whatever happens; the worker still
    # plans in a process of its own (fleet.planning), which multiprocessing refuses a daemon. That
    # process ends with this one (its pipes close), so this worker may call itself not a daemon.
    multiprocessing.current_process().daemon = False
    asyncio.run(_Serve(conn, show, urls, rate_hz, *options).run())


class _Serve:
    """The worker's side: one Fleet, driven by the coordinator's commands."""

    def __init__(
        self,
        conn,
        show: Show,
        urls: list[str],
        rate_hz: float,
        envelope=None,
        bubble_m=None,
        lights=None,
        network=0,
        time_scale=1.0,
    ) -> None:
        self.conn = conn
        self.fleet = Fleet(show, urls, rate_hz, envelope, bubble_m, lights, [network] * len(urls), time_scale)
        # The coordinator chooses the spares, from every worker's (ShardedFleet.refill).
        self.fleet.auto_swap = False
        self.fleet.whole_fleet = False  # and plans the ways down, for every worker's drones
        self.streaming: asyncio.Task | None = None

    def _state(self) -> None:
        streaming = self.streaming is not None and not self.streaming.done()
        self.conn.send(("state", (self.fleet.snapshot(), list(self.fleet.record.alerts), streaming)))

    async def _push_state(self) -> None:
        while self.streaming is not None and not self.streaming.done():
            self._state()
            await asyncio.sleep(STATE_PERIOD_S)
        self._state()

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        tasks = set()
        try:
            while True:
                try:
                    command, args = await loop.run_in_executor(None, self.conn.recv)
                except (EOFError, OSError):
                    break  # the coordinator is gone
                if command == "close":
                    break
                if command == "abort":
                    self.fleet.abort()
                    continue
                try:
                    reply = await getattr(self, f"do_{command}")(*args)
                except Exception as e:  # noqa: BLE001 - every failure goes back as one line
                    log.exception("GCS worker: %s failed", command)  # the whole story on the worker's stderr
                    self.conn.send(("error", str(e) or type(e).__name__))
                    continue
                self.conn.send(("reply", reply))
                if command == "go":
                    tasks.add(loop.create_task(self._push_state()))
        finally:
            for task in tasks:
                task.cancel()
            await self.fleet.close()

    async def do_connect(self, timeout_s: float) -> list[int]:
        await self.fleet.connect(timeout_s)
        return [s.sysid for s in self.fleet.sessions]

    async def do_check(self):
        return await self.fleet.check_drones()

    async def do_slots(self, slot_of: dict[int, int], origins: np.ndarray, spare_row0: int) -> None:
        self.fleet.take_slots(slot_of, origins, spare_row0)

    async def do_keepouts(self):
        return self.fleet.keepouts()

    async def do_send_spare(self, sysid: int, slot: int, t: float, elsewhere) -> bool:
        return await self.fleet.send_spare(self.fleet._index(sysid), slot, t, elsewhere)

    async def do_call_off(self, slot: int) -> None:
        self.fleet.call_off_spare(slot)

    async def do_give_up_slot(self, slot: int) -> None:
        self.fleet.give_up_slot(slot)

    async def do_arm(self) -> float:
        lead = await self.fleet.hold_first()  # streaming from now on, until the coordinator names T (do_go)
        self.streaming = asyncio.get_running_loop().create_task(self.fleet.stream())
        return lead

    async def do_rate(self) -> float:
        return self.fleet.ticks.rate_hz(self.fleet.clock.now())

    async def do_go(self, t0: float) -> None:
        self.fleet.anchor_heights()
        self.fleet.t0 = t0

    async def do_leg(self, leg: Leg) -> None:
        self.fleet.fly_leg(leg)

    async def do_aloft(self, elsewhere):
        return await self.fleet.send_spares_aloft(elsewhere)

    async def do_aloft_elsewhere(self, ways) -> None:
        self.fleet.aloft_elsewhere = ways

    async def do_stop_exits(self):
        stopping = [*self.fleet.aloft, *self.fleet.exits]
        return (*self.fleet.stop_exits(), self.fleet.hovering_at_stop(), self.fleet.held_apart_m(stopping))

    async def do_land_all(self) -> None:
        await self.fleet.land_all()

    async def do_hold_all(self) -> None:
        await self.fleet.hold_all()

    async def do_return_all(self) -> None:
        await self.fleet.return_all()

    async def do_light_test(self, sysids: list[int] | None) -> list[str]:
        return await self.fleet.light_test(sysids)

    async def do_land_one(self, sysid: int) -> None:
        await self.fleet.land_one(sysid)

    async def do_inject(self, sysid: int, fault: str) -> None:
        await self.fleet.inject_failure(sysid, fault)

    async def do_kill_one(self, sysid: int) -> None:
        await self.fleet.kill_one(sysid, confirm=True)

    async def do_finish(self, timeout_s: float) -> FlightRecord:
        if self.streaming is not None:
            self.fleet.abort()
            await self.streaming
        return await self.fleet.finish(timeout_s)
