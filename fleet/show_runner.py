"""Fly a planned show: one MAVSDK instance, one session per drone, one show clock.

Ground setup matches each drone's home (from its GPS) to the show's ground slots with an optimal
assignment; setpoints (position, velocity and acceleration feed-forward) are sampled from the
show's trajectories on the show clock, converted to each drone's own local NED frame (PX4's
origin is its home), and streamed at ``rate_hz``. Colours go out on each drone's light channel
(fleet/lights.py) at changes and along fades, within its budget, after the setpoints. Every end,
normal or aborted, lands every drone.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import math
import re
import traceback
import warnings
from concurrent.futures import ThreadPoolExecutor
from contextlib import suppress
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.offboard import OffboardError

from fleet.alerts import LINK_ALERT_S, Alert
from fleet.bubbles import CATCH_UP_PER_S, CATCH_UP_S, HARD_CLEARANCE_M, Bubbles, bubble_radius_m
from fleet.clock import Leg, ShowClock
from fleet.commands import FAULTS, FleetCommands
from fleet.emergencies import Emergencies
from fleet.frames import ned_to_show, show_to_ned
from fleet.held_drones import HeldDrones
from fleet.light_test import LightTest
from fleet.lights import NOT_FLYING, OFF_PROGRAM, ColourLog, ColourTrace, Lights, LightStream
from fleet.networks import number_ranges, why_missing
from fleet.planning import PlanningProcess
from fleet.position_source import position_problem
from fleet.predictive_fence import ABORT_AT, PredictiveFence
from fleet.session import Session
from fleet.spare_swaps import SpareSwaps
from fleet.stream_rate import RATE_WINDOW_S, StreamTooSlow, TickRate, check_rate
from fleet.vehicle_params import Envelope, requirements
from planner.assignment import assign
from planner.descent import plan_descent
from planner.errors import InputError
from planner.geodesy import latlon_to_local, local_to_latlon
from planner.insertion import Way
from planner.sampling import min_spacing
from planner.show import Show

log = logging.getLogger(__name__)

SLOT_TOLERANCE_M = 1.5
MIN_BATTERY_PCT = 60.0  # preflight: enough charge for a show
#: Preflight waits this long (show seconds) for a battery under the minimum to report again: MAVSDK
#: keeps the last reading it had (SYS_STATUS at 5 Hz, BATTERY_STATUS at 0.5-1 Hz), 0 % before any.
BATTERY_HEARD_S = 3.0
#: Preflight gives a light this long (show seconds) to be driven as commanded, and one whose
#: outputs PX4 does not report this long (PX4 reads its parameters once a second).
LIGHTS_LIVE_S = 3.0
LIGHTS_UNSEEN_S = 1.2
LOW_BATTERY_PCT = 30.0  # in flight: warn well before PX4's own low-battery failsafe (BAT_LOW_THR 15 %)
DEVIATION_ALERT_M = 2.0
START_LEAD_S = 2.0
#: A stream started before T holds the first setpoints until T is named, at most this long.
UNTIL_NAMED_S = 3600.0
#: From naming T to T: time for every worker process to hear it.
GO_LEAD_S = 0.5
#: Links per MAVSDK instance. MAVSDK 4 sends each of its systems' PINGs "to all" on every link
#: of its instance, so n links cost n^2/5 messages a second whatever the time scale (500 for a
#: worker's 50, and as many replies): instances of 10 links cut that fivefold.
LINKS_PER_MAVSDK = 10
#: Seconds between repeats of the first setpoints while a fleet arms (PX4 wants them within 0.5 s).
KEEP_FIRST_S = 0.1
#: Telemetry older than this is not judged by the bubbles (its age times the speed is no longer a
#: fair correction mid-transition).
BUBBLE_MAX_AGE_S = 0.5
#: A gap between the stream's ticks longer than this many periods is a stall of this GCS (the
#: drones got no setpoints meanwhile), not a drone's fault (ticks are 50-70 ms apart at 20 Hz).
STALL_TICKS = 5
#: A battery's use is judged over at least this much of the show; PX4's BAT_LOW_THR stays in reserve.
BATTERY_WATCH_S = 10.0
BATTERY_RESERVE_PCT = 15.0
AIRBORNE_M = 1.0  # higher above home than this, a drone is in the air (recovering a show)
#: Until T, and once the plan is on the ground, setpoints sit this far under it: PX4 takes off as
#: soon as its setpoint is above its estimate, and a standing drone's height estimate wanders
#: (PX4 SITL: 0.25-0.5 m).
HOLD_BELOW_M = 0.5
#: Just before T each drone on the ground takes its height estimate as the ground (anchor_heights),
#: unless the estimate is further off than this (then it keeps the ground it was located on).
ANCHOR_MAX_M = 1.0
#: At the end, a drone armed but silent this long (show seconds) is not waited for.
SILENT_AT_END_S = 5.0
#: At the end of a leg on the ground: a drone this close to the ground counts as down, and the
#: last setpoint is held at most this long for the slow ones before LAND.
DOWN_M = 0.15
SETTLE_S = 8.0


class PreflightError(InputError):
    """The fleet is not ready: names each drone and why."""


def check_show(show: Show, connected: int) -> None:
    """The show itself may fly with this many drones."""
    if not show.separation.ok or show.kinematics.violations(show.limits):
        raise PreflightError(f"show {show.name!r} does not pass its certificate; run dls check on it")
    if connected < show.drones:
        raise PreflightError(f"the show needs {show.drones} drones, {connected} are connected")


def refusal(problems: list[str]) -> PreflightError:
    """Preflight's one line for any number of problems: one shared by several drones is said
    once, with the drones as runs ("... (TIMEOUT): drones 49 to 58, 1009 to 1020")."""
    drones: dict[str, list[int]] = {}
    for p in problems:
        m = re.fullmatch(r"drone (\d+): (.*)", p, flags=re.S)
        drones.setdefault(m[2] if m else p, []).extend([int(m[1])] if m else [])
    parts = [
        what if not ids else f"drone {ids[0]}: {what}" if len(ids) == 1 else f"{what}: drones {number_ranges(ids)}"
        for what, ids in drones.items()
    ]
    return PreflightError("preflight failed: " + "; ".join(parts))


def spare_ready(state: DroneState) -> bool:
    """A spare standing by (not spent or out), heard from, on the ground or waiting aloft (in
    OFFBOARD, on its own way), with a battery for a show."""
    return (
        state.role == "spare"
        and state.link_age_s <= LINK_ALERT_S
        and (state.pos_show_m[2] < AIRBORNE_M or (state.armed and state.mode == "OFFBOARD"))
        and state.battery_pct >= MIN_BATTERY_PCT
    )


def match_slots(homes_m: np.ndarray, slots_m: np.ndarray, sysids: list[int]) -> tuple[dict[int, int], list[str]]:
    """Ground setup: drones are interchangeable, so each show slot gets the drone standing nearest
    in the optimal assignment; returns (slot of each drone index, problems naming drones too far
    from their slot). Drones left over are spares and stay on the ground."""
    known = np.flatnonzero(np.isfinite(homes_m).all(axis=1))
    problems = [f"drone {sysids[k]}: no home position yet" for k in sorted(set(range(len(homes_m))) - set(known))]
    if len(known) < len(slots_m):
        return {}, problems + [f"{len(slots_m)} slots need as many drones, {len(known)} reported a home"]
    a = assign(homes_m[known], slots_m)
    slot_of = {}
    for k, j in zip(known, a.goal_of_drone):
        if j < 0:
            continue
        off = float(np.linalg.norm(homes_m[k, :2] - slots_m[j, :2]))
        if off > SLOT_TOLERANCE_M:
            problems.append(
                f"drone {sysids[k]}: {off:.1f} m from the nearest free slot {j} (tolerance {SLOT_TOLERANCE_M:g} m)"
            )
        slot_of[int(k)] = int(j)
    return slot_of, problems


def _resampled(times_s: list[float], rows: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Record rows (T, R, 3) taken at ``times_s``, linearly interpolated to the times ``t`` (NaN outside)."""
    tr, fr = np.asarray(times_s), rows
    k = np.clip(np.searchsorted(tr, t), 1, len(tr) - 1) if len(tr) > 1 else np.zeros(len(t), int)
    lo = np.maximum(k - 1, 0)
    w = np.clip((t - tr[lo]) / np.maximum(tr[k] - tr[lo], 1e-9), 0.0, 1.0)[:, None, None]
    out = fr[lo] + (fr[k] - fr[lo]) * w
    out[(t < tr[0]) | (t > tr[-1])] = np.nan
    return out


@dataclass(frozen=True)
class DroneState:
    """One row of the fleet snapshot the GCS shows."""

    sysid: int
    slot: int | None
    pos_show_m: tuple[float, float, float]
    armed: bool
    mode: str
    battery_pct: float
    gps_ok: bool
    link_age_s: float
    led_rgb: tuple[int, int, int]
    tracking_error_m: float
    #: In the show ("show", at ``slot``), "spare", "joining" or "leaving" its slot, "held" off its
    #: plan (PX4 Hold), "lost" (no link) or "out" (landed, or never flew).
    role: str = "show"
    #: Where its plan (the show, or its own way in or out) puts it now, and its flown velocity.
    planned_show_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    vel_show_mps: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    #: Its GPS's fix ("RTK fixed", "3D fix", ...) and how far its true position may be from its own.
    gps_fix: str = ""
    position_uncertainty_m: float = math.nan
    #: The slot a drone taken out of the show flew (its hole, kept empty on the operator's veto).
    left_slot: int | None = None


_EVENT_AT = re.compile(r"t=(-?\d+(?:\.\d+)?) s ")


def events_in_order(*parts: list[str]) -> list[str]:
    """Events from several processes (each list in its own order) as one, in show time; one
    without a time (preflight's) stays after the one before it."""
    keyed = []
    for events in parts:
        at = -math.inf
        for e in events:
            found = _EVENT_AT.match(e)
            at = float(found.group(1)) if found else at
            keyed.append((at, e))
    return [e for _, e in sorted(keyed, key=lambda pair: pair[0])]


@dataclass
class FlightRecord:
    """What happened, for the flight report: per tick, planned and flown positions (show frame)."""

    t_s: list[float] = field(default_factory=list)
    planned_m: list[np.ndarray] = field(default_factory=list)
    flown_m: list[np.ndarray] = field(default_factory=list)
    #: The record row (show slot, then spares) of each column of ``planned_m`` and ``flown_m``; None
    #: for every row in order. A GCS worker keeps only its own drones' rows: a row for each of a
    #: 1,588-drone show's slots in each of 32 workers, 20 times a second, filled the machine's memory.
    rows: list[int] | None = None
    send_times: dict[int, list[float]] = field(default_factory=dict)
    start_skew_s: dict[int, float] = field(default_factory=dict)
    leds_sent: int = 0
    #: Light commands sent to each drone (system id -> show clock times), and the ticks whose
    #: lights waited for the next because the setpoints took the first half of the tick.
    light_times: dict[int, list[float]] = field(default_factory=dict)
    lights_deferred: int = 0
    #: Each drone's flown colours against the plan (actuator lights, from PX4's own outputs).
    colours: dict[int, ColourTrace] = field(default_factory=dict)
    alerts: list[Alert] = field(default_factory=list)
    slot_of_drone: dict[int, int] = field(default_factory=dict)
    #: Commands and what they did (pause, resume, abort), in the order they happened.
    events: list[str] = field(default_factory=list)
    #: Drones whose link was lost in flight: system id -> show time it went silent (first time).
    lost: dict[int, float] = field(default_factory=dict)

    @staticmethod
    def merge(records: list[FlightRecord]) -> FlightRecord:
        """One record from those of fleet shards (each flew some of the drones, on the same show
        clock but its own ticks): the others' rows, planned and flown, are interpolated to the
        first's ticks."""
        events = events_in_order(*(r.events for r in records))
        records = [r for r in records if r.t_s] or records[:1]
        base = records[0]
        out = FlightRecord(list(base.t_s))
        columns = [r.rows if r.rows is not None else list(range(len(r.flown_m[0]))) for r in records if r.t_s]
        width = max((max(c) + 1 for c in columns if c), default=0)
        t = np.asarray(base.t_s)
        for name in ("planned_m", "flown_m"):
            full = np.full((len(t), width, 3), np.nan)
            for r, cols in zip((r for r in records if r.t_s), columns):
                data = np.stack(getattr(r, name))
                data = data if r is base else _resampled(r.t_s, data, t)
                full[:, cols] = np.where(np.isnan(full[:, cols]), data, full[:, cols])
            setattr(out, name, list(full))
        for r in records:
            out.send_times.update(r.send_times)
            out.start_skew_s.update(r.start_skew_s)
            out.slot_of_drone.update(r.slot_of_drone)
            out.leds_sent += r.leds_sent
            out.lights_deferred += r.lights_deferred
            out.light_times.update(r.light_times)
            out.colours.update(r.colours)
            out.alerts += r.alerts
            out.lost.update(r.lost)
        out.events = events
        return out

    def tracking_error(self) -> np.ndarray:
        """RMS error per row (show slot, then spares) over the flight (m); NaN for a row never flown."""
        planned, flown = np.stack(self.planned_m), np.stack(self.flown_m)
        with warnings.catch_warnings():  # a spare that never flew has no samples
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.sqrt(np.nanmean(np.sum((planned - flown) ** 2, axis=2), axis=0))

    def drones_flown(self) -> int:
        """Rows with a flown position at some tick (a spare that stayed down has none)."""
        return int(np.isfinite(np.stack(self.flown_m)).all(axis=2).any(axis=0).sum()) if self.flown_m else 0

    def min_flown_separation(self) -> float:
        finite = (pos[np.isfinite(pos).all(axis=1)] for pos in self.flown_m)
        return min((min_spacing(pos) for pos in finite), default=np.inf)


class Fleet(HeldDrones, Emergencies, SpareSwaps, LightTest, FleetCommands):
    def __init__(
        self,
        show: Show,
        urls: list[str],
        rate_hz: float = 20.0,
        envelope: Envelope | None = None,
        bubble_m: float | None = None,
        lights: Lights | None = None,
        networks: list[int] | None = None,
        time_scale: float = 1.0,
    ) -> None:
        """``urls``: one MAVSDK URL per drone (or per radio); ``networks``: the network of each
        (default: all on network 0); ``time_scale``: show seconds per real second (simulators
        running at that speed only)."""
        self.show, self.urls, self.rate_hz, self.envelope = show, urls, rate_hz, envelope or Envelope()
        self.networks = list(networks) if networks is not None else [0] * len(urls)
        self.lights = lights or Lights()
        self.colour_log = ColourLog()
        self._step_timers: set[asyncio.TimerHandle] = set()  # light steps sent at their instant
        self.sessions: list[Session] = []
        self.slot: dict[int, int] = {}  # session index -> show slot
        #: session index -> where its local NED origin (PX4's EKF origin, at the ground) lies in the
        #: show frame: not its home, which PX4 moves at every arming while the origin stays put.
        self.origin_show_m: dict[int, np.ndarray] = {}
        self.record = FlightRecord()
        self.clock = ShowClock(scale=time_scale)
        self.leg = Leg(show.trajectory)  # what the drones fly on the clock: the show, or a way out
        #: session index -> its own certified way, off the shared leg: out of the show, or a spare's in
        self.ways: dict[int, Leg] = {}
        self.row: dict[int, int] = {}  # session index -> its row in the flight record
        self._column: dict[int, int] = {}  # session index -> its column in the record's arrays
        self.spares: list[int] = []  # session indices of spares standing by (on the ground, or aloft)
        #: Spares wait aloft, dark behind the show (or at the staging layer above their spots), if
        #: their way there is certified (``planner.insertion.plan_aloft``); session index -> that
        #: way, on show time.
        self.spares_aloft = False
        self.aloft: dict[int, Leg] = {}
        self.aloft_elsewhere: tuple[Way, ...] = ()  # other GCS workers' spares aloft (as a worker)
        self.auto_swap = True  # a drone taken out mid-show is replaced by a spare, if one can be
        self._swapping = asyncio.Lock()
        self._spent: set[int] = set()  # spares that failed to take off
        self._told: dict[int, str] = {}  # holes the operator has been told stay empty, and why
        self._wanted: set[int] = set()  # slots the operator asked a spare for (swap)
        self._vetoed: set[int] = set()  # slots the operator keeps empty (keep_hole)
        self._left: dict[int, int] = {}  # session index -> the slot it flew before it was taken out
        self._refused = False  # the last way down asked for was refused
        self._landing: set[int] = set()  # held drones told to come straight down, falling, or landed by PX4
        self._grounded: set[int] = set()  # held drones come down (their columns but a spot now)
        self._hovering: set[int] = set()  # held drones told to hover until the show's end
        self._lost_at: dict[int, tuple[np.ndarray, float]] = {}  # lost drone -> where it hovers, clearance kept
        self.insertion_planned_s = 0.0  # how long the last spare's way in took to plan
        self._ending = False  # the show's end is flown clear of drones taken out
        # The whole fleet's ways (the way down, the end clear of drones taken out) are this fleet's
        # to plan; a GCS worker's are its coordinator's, who knows every worker's drones.
        self.whole_fleet = True
        self._charge: dict[int, tuple[float, float]] = {}  # sysid -> (show time, battery %) first seen
        self._abort = asyncio.Event()
        self._aborting = asyncio.Lock()
        self.mavsdks: list[Mavsdk] = []  # one per LINKS_PER_MAVSDK links of a network
        self.lost: dict[int, float] = {}  # sysid -> show time its link was lost
        self.deviating: set[int] = set()
        self.low_battery: set[int] = set()
        self.modes: dict[int, str] = {}  # sysid -> flight mode last seen while streaming
        self.leds: dict[int, tuple[int, int, int]] = {}  # sysid -> last colour sent
        self.errors: dict[int, float] = {}  # sysid -> latest tracking error
        # Each drone's bubble (fleet/bubbles.py): by default what the certificate allows, 0 for none.
        self.bubbles = Bubbles(bubble_radius_m(show.separation.min_distance_m) if bubble_m is None else bubble_m)
        self.held: dict[int, np.ndarray] = {}  # session index -> where it was held off its plan (show frame)
        #: Held drones flying out of the show, dark, on a certified way (``planner.leaving.plan_held_exit``),
        #: on show time; and those that may (they tracked their plan: only their position was in doubt).
        self.exits: dict[int, Leg] = {}
        self._may_fly_out: set[int] = set()
        self._no_way_out: dict[int, str] = {}  # why the last way out for a held drone was refused
        fence = show.geofence
        self.fence_watch = None if fence is None else PredictiveFence(fence, show.limits.a_mps2)
        self._tasks: set[asyncio.Task] = set()  # reports in flight (kept so they are not collected)
        self._keeping: asyncio.Task | None = None  # the first setpoints, until the stream starts
        self.ticks = TickRate(rate_hz)
        self._streaming: asyncio.Task | None = None  # the stream ``start`` began
        self.planning = PlanningProcess()  # ways out and in, planned off the streaming process

    @property
    def bubble_radius_m(self) -> float:
        return self.bubbles.radius_m

    @property
    def t0(self) -> float | None:
        """The start instant (CLOCK_MONOTONIC) of the show clock."""
        return self.clock.t0

    @t0.setter
    def t0(self, value: float | None) -> None:
        self.clock.t0 = value

    # --- connection and preflight -------------------------------------------------------------

    async def connect(self, timeout_s: float = 20.0) -> None:
        """A MAVSDK instance for each LINKS_PER_MAVSDK links of a network, every link added; then
        a session per drone, in the order of their show numbers. Two drones answering with one
        system id on a network are refused, naming their links."""
        self.planning.start()
        loop = asyncio.get_running_loop()
        loop.set_default_executor(ThreadPoolExecutor(max_workers=max(32, 4 * len(self.urls))))
        groups: dict[int, list[str]] = {}
        for url, network in zip(self.urls, self.networks):
            groups.setdefault(network, []).append(url)
        chunks = [
            (n, urls[i : i + LINKS_PER_MAVSDK])
            for n, urls in groups.items()
            for i in range(0, len(urls), LINKS_PER_MAVSDK)
        ]
        for _, urls in chunks:
            mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            self.mavsdks.append(mavsdk)
            for url in urls:
                await mavsdk.add_any_connection(url)
        deadline = self.clock.deadline(timeout_s)
        found = []
        while not deadline.passed():
            found = [await m.get_systems() for m in self.mavsdks]
            if all(len(systems) >= len(urls) for systems, (_, urls) in zip(found, chunks)):
                break
            await asyncio.sleep(0.2)
        ids = [[await s.get_system_id() for s in systems] for systems in found]
        heard: dict[int, set[int]] = {n: set() for n in groups}  # distinct ids per network
        for sysids, (n, _) in zip(ids, chunks):
            heard[n] |= set(sysids)
        # Fewer than links: MAVSDK took two drones with one id for one within an instance, or
        # two instances each heard one of them, or a link is silent.
        short = [n for n, urls in groups.items() if len(heard[n]) < len(urls)]
        if short:
            await self.close()  # frees the ports, so that what arrives on them can be heard
            n = short[0]
            why = await loop.run_in_executor(
                None, partial(why_missing, n, groups[n], len(heard[n]), timeout_s, real=self.clock.real)
            )
            raise PreflightError(why)
        sessions = [
            Session(s, i, n, self.clock)
            for systems, sysids, (n, _) in zip(found, ids, chunks)
            for s, i in zip(systems, sysids)
        ]
        self.sessions = sorted(sessions, key=lambda s: s.sysid)
        log.info("connected %d drones over %d MAVSDK instances", len(self.sessions), len(self.mavsdks))
        for s in self.sessions:
            s.direct_setpoints = self.clock.scale != 1.0
            s.start_telemetry()

    async def preflight(self) -> None:
        """Ready, params set, each drone on its own slot; otherwise refuse, naming every drone."""
        check_show(self.show, len(self.sessions))
        problems, here, origins = await self.check_drones()
        slots, more = match_slots(here, self.show.slots_m, [s.sysid for s in self.sessions])
        self.take_slots(slots, origins)
        if problems + more:
            raise refusal(problems + more)

    async def check_drones(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Each drone armable with GPS and home, show parameters set, battery enough: the problems
        (naming the drone), and where every drone stands and its local frame's origin, both in the
        show frame (N, 3) each (``locate``)."""
        problems = []
        for s, was in zip(self.sessions, await asyncio.gather(*(s.hold_if_needed() for s in self.sessions))):
            if was:
                self.record.events.append(f"preflight: drone {s.sysid} was in {was}; switched to HOLD so it can arm")
        reasons = await asyncio.gather(*(s.wait_ready() for s in self.sessions))
        for s, why in zip(self.sessions, reasons):
            if why:
                problems.append(f"drone {s.sysid}: {why}")
        motion = requirements(self.show.limits, self.envelope)
        applied = await asyncio.gather(*(s.apply_show_params(motion) for s in self.sessions))
        for s, issues in zip(self.sessions, applied):
            problems += [f"drone {s.sysid}: {p}" for p in issues]
        if self.show.geofence is not None:
            fence, f = self.show.geofence, self.show.frame
            latlon = [local_to_latlon(p, f.origin_lat_deg, f.origin_lon_deg, f.heading_deg) for p in fence.polygons]
            args = (latlon, list(fence.inclusion), fence.max_altitude_m, fence.action)
            fenced = await asyncio.gather(*(s.upload_fence(*args) for s in self.sessions))
            for s, issues in zip(self.sessions, fenced):
                problems += [f"drone {s.sysid}: {p}" for p in issues]
        lit = await asyncio.gather(*(s.prepare_lights(self.lights.channel(s.sysid)) for s in self.sessions))
        for s, issues in zip(self.sessions, lit):
            problems += [f"drone {s.sysid}: {p}" for p in issues]
        problems += await self._lights_live()
        await asyncio.gather(*(s.apply_show_rates() for s in self.sessions))
        await self._batteries_heard()
        for s in self.sessions:
            if why := position_problem(
                s.telemetry.gps_fix, self.position_uncertainty_m(s), self.bubbles.radius_m, HARD_CLEARANCE_M
            ):
                problems.append(f"drone {s.sysid}: {why}")
            if not s.telemetry.battery_pct >= MIN_BATTERY_PCT:
                problems.append(
                    f"drone {s.sysid}: battery {s.telemetry.battery_pct:.0f} % is below {MIN_BATTERY_PCT:.0f} %"
                )
        return (problems, *await self.locate())

    async def _lights_live(self) -> list[str]:
        """Each actuator light sent dark until PX4 reports its outputs driven. PX4 reads its
        parameters once a second and takes changed output functions only while disarmed: armed
        0.1 s after its light was assigned, a drone on PX4 SITL flew its whole show dark. A light
        PX4 does not report (feedback off) gets that second; one that stays undriven is refused."""
        waiting = {s: c for s in self.sessions if (c := self.lights.channel(s.sysid)).kind == "actuator"}
        if not waiting:
            return []
        since = self.clock.real()
        blind_until = self.clock.deadline(LIGHTS_UNSEEN_S / self.clock.scale)
        deadline = self.clock.deadline(LIGHTS_LIVE_S / self.clock.scale)
        seen: dict[Session, np.ndarray] = {}
        while waiting and not deadline.passed():
            for s, c in list(waiting.items()):
                s.light_now(c, (0, 0, 0))
                outputs = s.light_outputs_us(c, since)
                if outputs is not None:
                    seen[s] = outputs
                lo, hi = s.light_range_us  # driven: within MIN..MAX (disarmed sits below: 900 µs on SITL)
                if (c.feedback_hz <= 0 and blind_until.passed()) or (
                    outputs is not None and ((lo - 1 <= outputs) & (outputs <= hi + 1)).all()
                ):
                    del waiting[s]
            await self.clock.sleep(0.25)
        problems = []
        for s, c in waiting.items():
            a, b = c.outputs[0], c.outputs[-1]
            lo, hi = s.light_range_us
            told = "/".join(f"{u:.0f}" for u in seen[s]) + " µs" if s in seen else "nothing (ACTUATOR_OUTPUT_STATUS)"
            problems.append(
                f"drone {s.sysid}: its light's outputs {c.driver}{a}-{b} did not follow a command in "
                f"{LIGHTS_LIVE_S:.0f} s (PX4 reported {told}; driven is {lo.min():.0f}-{hi.max():.0f} µs); PX4 takes "
                f"changed output functions only while disarmed: check {c.driver}_FUNC{a}-{b}, or reboot the drone"
            )
        return problems

    async def _batteries_heard(self) -> None:
        """The status refreshed, with every battery under the minimum given BATTERY_HEARD_S to report
        again (on a busy GCS the checks can come before a drone's first or latest report)."""
        deadline = self.clock.deadline(BATTERY_HEARD_S / self.clock.scale)
        self.refresh_status()
        while any(not s.telemetry.battery_pct >= MIN_BATTERY_PCT for s in self.sessions) and not deadline.passed():
            await asyncio.sleep(0.25)
            self.refresh_status()

    async def locate(self) -> tuple[np.ndarray, np.ndarray]:
        """Where every drone is now (show frame; on the ground at height 0, in the air at its height
        above home) and where its local NED origin lies, from its global and local positions read
        together. PX4's local origin is where its estimator started, which after a first flight on
        the same boot (or a drone carried to its slot) is not where it stands."""
        h, f = self.show.frame.heading_deg, self.show.frame
        fixes = await asyncio.gather(*(s.frame_fix() for s in self.sessions))
        latlon = np.array([x[:2] for x in fixes], dtype=float).reshape(-1, 2)
        xy = latlon_to_local(latlon, f.origin_lat_deg, f.origin_lon_deg, f.heading_deg).reshape(-1, 2)
        height = np.array([x[2] for x in fixes], dtype=float)
        here = np.column_stack([xy, np.where(height > AIRBORNE_M, height, 0.0)])
        local = ned_to_show(np.array([x[3] for x in fixes], dtype=float).reshape(-1, 3), h)
        return here, here - local

    async def homes_show_m(self) -> np.ndarray:
        """Every drone's home (its GPS home position) in the show frame, on the ground: (N, 3)."""
        f = self.show.frame
        latlon = np.array([await s.home_latlon() for s in self.sessions]).reshape(-1, 2)
        local = latlon_to_local(latlon, f.origin_lat_deg, f.origin_lon_deg, f.heading_deg)
        return np.column_stack([local.reshape(-1, 2), np.zeros(len(latlon))])

    def take_slots(self, slot_of: dict[int, int], origins: np.ndarray, spare_row0: int = 0) -> None:
        """Fly session k from show slot ``slot_of[k]``; ``origins[k]``: its local frame's origin.
        The others are spares: each gets a row in the record after the show's slots (from row
        ``show.drones + spare_row0``: a worker's spares after those of the workers before it)."""
        self.slot = dict(slot_of)
        self.origin_show_m = {k: origins[k] for k in range(len(origins))}
        self.spares = [k for k in range(len(origins)) if k not in slot_of]
        first = self.show.drones + spare_row0
        self.row = {**self.slot, **{k: first + n for n, k in enumerate(self.spares)}}
        self.record.slot_of_drone = {self.sessions[k].sysid: j for k, j in self.row.items()}
        self.record.rows = sorted(self.row.values())
        column = {r: c for c, r in enumerate(self.record.rows)}
        self._column = {k: column[r] for k, r in self.row.items()}

    # --- flying ---------------------------------------------------------------------------------

    def _local_setpoints(self, drones: list[int], t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration setpoints (each (len(drones), 3)) in each drone's own
        NED frame, whose origin is its local origin; the acceleration with the fleet's drag fed
        forward (``Envelope.drag_per_s``)."""
        h = self.show.frame.heading_deg
        pos, vel, acc = self.planned_kinematics(drones, t)
        acc = acc + self.envelope.drag_per_s * vel
        origins = np.array([self.origin_show_m[k] for k in drones]).reshape(-1, 3)
        return show_to_ned(pos - origins, h), show_to_ned(vel, h), show_to_ned(acc, h)

    def planned_kinematics(self, drones: list[int], t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What these drones (session indices) fly at clock time ``t``, in the show frame: the
        leg, or each one's own way out."""
        pos, vel, acc = (np.empty((len(drones), 3)) for _ in range(3))
        own = {**self.aloft, **self.exits}  # one-drone legs, off the show's slots
        staying = [n for n, k in enumerate(drones) if k not in self.ways and k not in own]
        if staying:
            pos[staying], vel[staying], acc[staying] = self.leg.kinematics(t, [self.slot[drones[n]] for n in staying])
        for n, k in enumerate(drones):  # the few leaving the show fly their own way out, spares aloft theirs
            if k in self.ways or k in own:
                p, v, a = self.ways[k].kinematics(t, [self.slot[k]]) if k in self.ways else own[k].kinematics(t, [0])
                pos[n], vel[n], acc[n] = p[0], v[0], a[0]
        return pos, vel, acc

    async def start(self) -> None:
        """Arm and hold the first setpoint in offboard while the motors spool up (PX4 gives no
        thrust for COM_SPOOLUP_TIME after arming) and the stream's rate is measured on its real
        load; then T for everyone, or, where the machine cannot keep the rate, no show: every drone
        is landed where it stands and StreamTooSlow says why (fleet/stream_rate.py)."""
        lead = await self.hold_first()
        await self.clock.sleep(max(lead, RATE_WINDOW_S))
        rate = self.ticks.rate_hz(self.clock.now())
        log.info("before takeoff the stream ran at %.1f setpoints a second to each of %d drones", rate, len(self.slot))
        try:
            check_rate(rate, self.rate_hz, len(self.slot))
        except StreamTooSlow:
            self.abort()
            await self.stream()
            await self.finish()
            raise
        self.anchor_heights()
        self.clock.start_in(GO_LEAD_S)

    async def hold_first(self) -> float:
        """Arm, enter offboard and stream the first setpoints until T is named (``t0``); returns
        the lead the drones need from now to T. A drone that fails to arm fails the start, and
        nobody is left armed on the ground."""
        try:
            await self.arm()
        except BaseException:
            await self.land_all()
            raise
        self.clock.start_in(UNTIL_NAMED_S)
        self._streaming = asyncio.get_running_loop().create_task(self._stream())
        return self.start_lead_s()

    def anchor_heights(self) -> None:
        """Just before T, each show drone standing on the ground takes the height its estimate has
        now as the ground. Located at connection, the ground had drifted by T on PX4 SITL (0.25-0.5 m
        up on a plain fix): the show then started that far off its plan, and PX4 lifted off only once
        the climbing setpoint passed the estimate, late, and 0.4 m behind its plan."""
        drones = list(self.slot)
        for k, height in zip(drones, self._last_seen_m(drones)[:, 2]):
            if abs(height) < ANCHOR_MAX_M:
                self.origin_show_m[k] = self.origin_show_m[k] - [0.0, 0.0, height]

    def _held_under_the_ground(self, drones: list[int], pos_ned: np.ndarray) -> None:
        """Before T and once the plan is on the ground, the setpoints (in place) of the drones on it
        HOLD_BELOW_M lower: PX4 then keeps them down at least thrust, where at the ground itself it
        chased a wandering estimate (SIH drones slid 0.9 m on the ground waiting for LAND)."""
        rows = [n for n, k in enumerate(drones) if k in self.slot and k not in self.ways]
        pos_ned[rows, 2] += HOLD_BELOW_M

    def start_lead_s(self) -> float:
        """From arming to T: at least every drone's spool-up and half a second."""
        spoolup = max((self.sessions[k].spoolup_s for k in [*self.slot, *self.aloft]), default=0.0)
        return max(START_LEAD_S, spoolup + 0.5)

    async def arm(self) -> None:
        """Arm every flying drone and enter offboard on the show's first setpoint. The stream must
        follow at once (PX4 leaves offboard after COM_OF_LOSS_T without setpoints)."""
        if self.spares_aloft:
            await self.send_spares_aloft()
        flying = [*self.slot, *self.aloft]
        self._keep_first(flying)
        await asyncio.gather(*(self.sessions[k].action.arm() for k in flying))
        await asyncio.gather(*(self.sessions[k].start_offboard() for k in flying))

    def _keep_first(self, drones: list[int]) -> None:
        """Send ``drones`` their first setpoints now and every KEEP_FIRST_S until the stream
        starts: PX4 takes OFFBOARD only on recent setpoints and leaves it after COM_OF_LOSS_T
        without them, and direct setpoints have no MAVSDK plugin repeating them."""
        first = self._local_setpoints(drones, 0.0)
        self._held_under_the_ground(drones, first[0])

        async def keep() -> None:
            while True:
                for n, k in enumerate(drones):
                    self.sessions[k].setpoint_now(*(x[n] for x in first))
                await self.clock.sleep(KEEP_FIRST_S)

        self._stop_keeping()
        self._keeping = asyncio.get_running_loop().create_task(keep())

    def _stop_keeping(self) -> None:
        if self._keeping is not None:
            self._keeping.cancel()
            self._keeping = None

    async def stream(self) -> None:
        """The show: setpoints at ``rate_hz`` on the show clock, LEDs at change points; until it
        ends (the stream ``start`` began, or one of its own after ``recover``)."""
        task, self._streaming = self._streaming, None
        await (task if task is not None else self._stream())

    async def _stream(self) -> None:
        # What exists now (modules, show, sessions) lives through the show: a full collection
        # walking it stalled a 50-drone loop by 0.2 s on a busy machine. While streaming, only
        # newer objects are collected.
        gc.freeze()
        try:
            await self._ticks()
        finally:
            gc.unfreeze()
            for handle in self._step_timers:
                handle.cancel()
            self._step_timers.clear()

    async def _ticks(self) -> None:
        self._stop_keeping()
        period = 1.0 / self.rate_hz
        channels = [self.lights.channel(s.sysid) for s in self.sessions]
        lights = LightStream(len(self.sessions), [c.budget_hz for c in channels])
        step_s = 1.0 / self.lights.default.budget_hz
        started = set()
        status_every = max(1, round(self.rate_hz))  # ticks: status once a second (PX4's HEARTBEAT is 1 Hz)
        tick = 0
        deadline = self.clock.now()
        settle_until = None
        last = None
        while not self._abort.is_set():
            now = self.clock.now()
            self.ticks.tick(now)
            t = max(0.0, now - self.t0)
            if last is not None and now - last > STALL_TICKS * period and now >= self.t0:
                self._stalled(t, now - last)
            last = now
            if self.leg.ended(t):
                # The plan is on the ground: hold its last setpoint until every drone heard from
                # is down (PX4 lags its setpoints), so LAND comes when they are at their slots.
                settle_until = settle_until or now + SETTLE_S
                if now >= settle_until or self._all_down():
                    break
            self._hand_over(t)
            self._end_clear_of_the_out(t)
            # A drone taken out of the show, or not heard from, gets no more setpoints or LEDs.
            flying = [k for k in self.slot if self.sessions[k].sysid not in self.lost]
            own = [*self.aloft, *self.exits]  # (dark)
            streamed = flying + [k for k in own if self.sessions[k].sysid not in self.lost]
            pos, vel, acc = self._local_setpoints(streamed, t)
            if now < self.t0 or self.leg.ended(t):
                self._held_under_the_ground(streamed, pos)
            for n, k in enumerate(streamed):
                s = self.sessions[k]
                s.setpoint_now(pos[n], vel[n], acc[n])
                self.record.send_times.setdefault(s.sysid, []).append(now)
                if now >= self.t0 and k not in started and k not in self.spares:  # (a spare starts later)
                    started.add(k)
                    self.record.start_skew_s[s.sysid] = now - self.t0
            ahead = [self._slot_colours(t + dt) for dt in (0.0, step_s / 2, step_s)]
            if now >= self.t0:
                self._log_colours(flying, t, ahead[0])
            lit = np.array([k for k in flying if channels[k].kind != "none"], dtype=int)
            if self.clock.now() - now > period / 2:  # setpoints first: the lights wait a tick
                self.record.lights_deferred += 1
            elif len(lit):
                self._send_lights(lights, channels, lit, now, ahead)
                if now >= self.t0:
                    self._time_steps(lights, channels, t, period)
            if tick % status_every == 0:  # keeps the snapshot's status fresh, and checks it in the show
                self.refresh_status()
                if now >= self.t0:
                    self._check_status(streamed, t)
                    self._refill_again()
            if now >= self.t0:
                await self._observe([*self.slot, *self.aloft, *self.exits], t)
                if self.ways or self.exits:
                    await self._land_the_left(t)
            tick += 1
            # Deadlines on a fixed grid, not a sleep after each tick: late wake-ups do not add up
            # (the rate stays rate_hz); after a long stall the grid restarts instead of bursting.
            deadline = max(deadline + period, self.clock.now() - period)
            await self.clock.sleep(deadline - self.clock.now())

    def _refill_again(self) -> None:
        """Holes still open are tried again once a second while spares stand by: what refused a
        spare (a neighbour passing, the failed drone's column, planning outrun by the show) may
        have gone."""
        if self.spares and not self._swapping.locked() and any(self._wants_spare(j) for j in self._holes()):
            self._spawn(self.refill())

    def _stalled(self, t: float, gap_s: float) -> None:
        """The stream itself stopped for ``gap_s`` (this machine was busy): the drones held their
        last setpoints meanwhile and are behind their plans by no fault of theirs. They are not
        judged on their bubbles until PX4 has brought them back; the operator is told."""
        until = t + CATCH_UP_S + CATCH_UP_PER_S * gap_s
        self.bubbles.excuse(until)
        detail = f"no setpoints for {gap_s:.2f} s (this GCS was busy); bubbles judged again from t={until:.1f} s"
        self.record.alerts.append(Alert("stream_stalled", detail, t))

    def _send_lights(self, stream: LightStream, channels, lit: np.ndarray, now: float, ahead) -> None:
        """The light commands due now (``stream`` decides) to drones ``lit`` (session indices),
        from the slots' colours now, half a budget interval and a whole one ahead."""
        slots = [self.slot[k] for k in lit]
        send, rgb = stream.due(now, lit, *(c[slots] for c in ahead))
        for k, c in zip(lit[send].tolist(), rgb):
            s = self.sessions[k]
            s.light_now(channels[k], c)
            self.leds[s.sysid] = tuple(c.tolist())
            self.record.light_times.setdefault(s.sysid, []).append(now)
        self.record.leds_sent += len(send)

    def _time_steps(self, stream: LightStream, channels, t: float, period: float) -> None:
        """A step in the light program before the next tick is sent at its instant, not at the
        tick after it (up to a tick late, more than a Skybrush frame)."""
        if self.leg.colors is not None:
            return
        tau, rate, _ = self.leg.state(t)
        if rate < 0.5:  # pausing or paused: the ticks are close enough in show time
            return
        loop = asyncio.get_running_loop()
        for step in self.show.lights.steps_in(tau, tau + period * rate).tolist():
            self._step_timers = {h for h in self._step_timers if h.when() > loop.time()}
            delay_s = (step - tau) / rate / self.clock.scale
            self._step_timers.add(loop.call_later(delay_s, self._step_now, stream, channels))

    def _step_now(self, stream: LightStream, channels) -> None:
        if self._abort.is_set():
            return
        now = self.clock.now()
        lit = np.array(
            [k for k in self.slot if self.sessions[k].sysid not in self.lost and channels[k].kind != "none"], dtype=int
        )
        if len(lit):
            colours = self._slot_colours(max(0.0, now - self.t0))
            self._send_lights(stream, channels, lit, now, (colours, colours, colours))

    def _slot_colours(self, t: float) -> np.ndarray:
        """Every show slot's planned colour at clock time ``t`` (float, (slots, 3)); a drone leaving
        the show goes dark."""
        colors = self.leg.colors_at(t, self.show.lights).astype(float)
        if self.ways:
            colors[[self.slot[k] for k in self.ways]] = 0.0
        return colors

    def _log_colours(self, flying: list[int], t: float, colours: np.ndarray) -> None:
        """The colour log's tick: each flying drone's planned colour, and the slot whose light
        program it follows while it flies the show's leg."""
        rows = len(self._column)
        rgb, slots = np.zeros((rows, 3), dtype=np.uint8), np.full(rows, NOT_FLYING, dtype=np.int16)
        program = self.leg.colors is None
        for k in flying:
            rgb[self._column[k]] = colours[self.slot[k]]
            slots[self._column[k]] = self.slot[k] if program and k not in self.ways else OFF_PROGRAM
        self.colour_log.add(t, self.leg.state(t)[0] if program else np.nan, rgb, slots)

    def colour_traces(self) -> dict[int, ColourTrace]:
        """What each actuator light showed (PX4's reported outputs) against the plan, per system id."""
        traces = {}
        for k, s in enumerate(self.sessions):
            channel = self.lights.channel(s.sysid)
            if channel.kind != "actuator" or not s.outputs or k not in self.row or self.t0 is None:
                continue
            samples = list(s.outputs)
            t = self.clock.at(np.array([at for at, _ in samples])) - self.t0
            outputs = np.array([values[:16] + [np.nan] * (16 - len(values[:16])) for _, values in samples])
            flown = channel.levels(outputs[:, [o - 1 for o in channel.outputs]], *s.light_range_us)
            traces[s.sysid] = self.colour_log.trace(self._column[k], t, flown, self.show.lights)
        return traces

    def _all_down(self) -> bool:
        """Every flying drone still heard from is within DOWN_M of the ground it took off from (its
        estimate's, as anchored at T: not its local frame's origin, which the estimate left)."""
        flying = [k for k in self.slot if self.sessions[k].sysid not in self.lost]
        return bool((self._last_seen_m(flying)[:, 2] < DOWN_M).all())

    async def _observe(self, flying: list[int], t: float) -> None:
        """The record's row for every drone flying (planned and flown, show frame) and the checks
        on them: link, tracking, bubbles, fence."""
        planned = np.full((len(self._column), 3), np.nan)  # this fleet's drones' rows (record.rows)
        flown = np.full_like(planned, np.nan)
        held = [k for k in self.held if self.sessions[k].link_age_s() <= LINK_ALERT_S]
        if held:  # the column kept clear below a held drone is from where it is now (and it is flown)
            self.held.update(zip(held, self._last_seen_m(held)))
            for s in (self.sessions[k] for k in held if self.sessions[k].sysid in self.lost):
                self._spawn(self._report_return(s, t, t - self.lost.pop(s.sysid)))  # (taken out while lost)
            flown[[self._column[k] for k in held]] = [self.held[k] for k in held]
            # A held drone PX4 lands itself (its battery failsafe, say, even out of our Hold) comes
            # down whatever we say: judged on its column.
            for k in [k for k in held if k not in self._landing and self.sessions[k].telemetry.mode == "LAND"]:
                self._landing.add(k)
                self._spawn(self._landed_by_px4(k, t))
            down = [k for k in held if k in self._landing and k not in self._grounded and self.held[k][2] < AIRBORNE_M]
            if down:  # its column is a spot on the ground now: a spare refused for it may go
                self._grounded.update(down)
                self._spawn(self.refill())
        pos, vel, _ = self.planned_kinematics(flying, t)
        planned[[self._column[k] for k in flying]] = pos
        heard, at = [], []
        for n, k in enumerate(flying):
            s = self.sessions[k]
            age = s.link_age_s()
            if age > LINK_ALERT_S:
                if s.sysid not in self.lost:
                    self.lost[s.sysid] = t - age
                    self.record.lost.setdefault(s.sysid, t - age)
                    self.record.alerts.append(
                        Alert("link_lost", f"link lost ({age:.1f} s without telemetry)", t, s.sysid)
                    )
                    self._spawn(self._silence(s))
                    self._spawn(self.refill())
                    self._spawn(self._keep_clear_of_lost(k, t, age))
                continue
            if s.sysid in self.lost:
                self._spawn(self._report_return(s, t, t - self.lost.pop(s.sysid)))
            heard.append(k)
            at.append(n)
        if heard:  # one frame conversion for all: per drone it was a third of the loop's time
            rows = [self._column[k] for k in heard]
            flown[rows] = self._last_seen_m(heard)
            aloft = {}
            low = np.minimum(flown[rows, 2], planned[rows, 2]) < AIRBORNE_M
            # The bubble compares where a drone said it was with where its plan was then: telemetry
            # is up to a few tens of ms old, 0.1-0.3 m at show speeds.
            ages = np.array([self.sessions[k].link_age_s() for k in heard])
            then = pos[at] - vel[at] * ages[:, None]
            off = np.linalg.norm(flown[rows] - then, axis=1).tolist()
            for n, (k, error) in enumerate(zip(heard, np.linalg.norm(flown[rows] - planned[rows], axis=1).tolist())):
                sysid = self.sessions[k].sysid
                self.errors[sysid] = error
                # Bubbles aloft only (lifting off late or touching down is no danger to anyone), and
                # on fresh telemetry: going silent is the link's alert, not a drone off its plan.
                if (
                    not low[n] and ages[n] <= BUBBLE_MAX_AGE_S
                ):  # (a held drone flying out: its doubt is in its way's clearance)
                    aloft[sysid] = off[n] + (0.0 if k in self.exits else self.position_uncertainty_m(self.sessions[k]))
                if error > DEVIATION_ALERT_M and sysid not in self.deviating:
                    self.deviating.add(sysid)
                    self.record.alerts.append(Alert("off_plan", f"{error:.1f} m off its plan", t, sysid))
            self._watch_bubbles(t, aloft)
            self._watch_fence(t, heard, flown[rows])
        self.record.t_s.append(t)
        self.record.planned_m.append(planned)
        self.record.flown_m.append(flown)

    async def _silence(self, s: Session) -> None:
        """A drone not heard from gets nothing more from the show, MAVSDK's repeated setpoint
        included; Hold, what its offboard-loss failsafe does (COM_OBL_RC_ACT), is asked for in
        case it still hears us."""
        with suppress(ActionError, OffboardError):
            await s.hold()

    def _watch_bubbles(self, t: float, errors: dict[int, float]) -> None:
        """The bubble layer: a drone outside its bubble past the grace is no longer where the
        certificate has it, and may not follow setpoints: PX4's own Hold stops it and no more
        setpoints go to it. It then comes straight down if nobody's remaining plan comes near
        the column below it; otherwise the show aborts to the ground clear of that column."""
        if self.leg.kind != "show" or self.bubbles.radius_m <= 0:
            return  # a way down is certified from where the drones stopped, with its own margins
        tripped = self.bubbles.check(t, errors)
        for sysid in tripped:
            u = self.position_uncertainty_m(self._session(sysid))
            known = f" and its position known to {u:.2f} m" if u >= 0.1 else ""
            detail = (
                f"{errors[sysid] - u:.2f} m from its plan{known}, outside its {self.bubbles.radius_m:.2f} m bubble; "
                "PX4 Hold"
            )
            self.record.alerts.append(Alert("bubble_left", detail, t, sysid))
            k, tel = self._index(sysid), self._session(sysid).telemetry
            # It followed its setpoints, or PX4's battery failsafe stopped it where it is: it may fly out.
            battery = tel.battery_pct <= self._session(sysid).battery_critical_pct
            if (errors[sysid] - u <= self.bubbles.radius_m or battery) and k not in self.exits:
                self._may_fly_out.add(k)
            self._take_out(k, hold=True)
        if len(tripped) >= ABORT_AT:  # many at once: the show's problem, not a drone's
            self._event(t, f"{len(tripped)} drones left their bubbles at once; the show aborts clear of them")
            self._spawn(self.abort_to_ground())
        else:
            for sysid in tripped:
                self._spawn(self._bring_down_held(self._index(sysid), t))

    def position_uncertainty_m(self, s: Session) -> float:
        """How far the drone's true position may be from what it reports: what the operator
        vouches for the fleet (``Envelope.position_error_m``), else its GPS's accuracy."""
        return self.envelope.position_error_m or s.telemetry.position_uncertainty_m

    def _index(self, sysid: int) -> int:
        """The session index of a connected drone."""
        return self.sessions.index(self._session(sysid))

    def _watch_fence(self, t: float, heard: list[int], flown_m: np.ndarray) -> None:
        """The predictive layer: a drone whose stopping point nears the fence is stopped by PX4's
        own Hold (no more setpoints go to it); several at once abort the show to the ground."""
        if self.fence_watch is None:
            return
        vel = ned_to_show(
            np.array([self.sessions[k].telemetry.vel_ned_mps for k in heard]), self.show.frame.heading_deg
        )
        sysids = [self.sessions[k].sysid for k in heard]
        breaches = self.fence_watch.check(sysids, flown_m, vel)
        if not breaches:
            return
        abort = self.fence_watch.aborts(len(breaches), len(self.sessions)) and self.leg.kind != "abort"
        for sysid, clearance in breaches:
            action = "the show aborts" if abort else "PX4 Hold"
            detail = (
                f"could be {abs(clearance):.1f} m {'inside' if clearance >= 0 else 'past'} the fence before it stops"
            )
            self.record.alerts.append(Alert("fence_predicted", f"{detail}; {action}", t, sysid))
        if abort:
            self._spawn(self.abort_to_ground())
            return
        for sysid, _ in breaches:
            self._take_out(self._index(sysid), hold=True)

    def _spawn(self, coro) -> None:
        """Run ``coro`` beside the streaming loop (kept until done, so it is not collected)."""
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._done)

    def _done(self, task: asyncio.Task) -> None:
        """A task beside the stream ended: one that failed is an alert (the stream flies on)."""
        self._tasks.discard(task)
        if not task.cancelled() and (exc := task.exception()) is not None:
            name = task.get_coro().__qualname__.rsplit(".", 1)[-1].strip("_").replace("_", " ")
            self.record.alerts.append(
                Alert("task_failed", f"{name} failed: {exc!r}", self.clock.elapsed() if self.t0 is not None else None)
            )
            traceback.print_exception(exc)

    def _check_status(self, flying: list[int], t: float) -> None:
        """Alerts from the status: a battery too low to finish the show, and a drone that left
        OFFBOARD (a pilot's switch or PX4's own failsafe; the show's setpoints no longer steer it),
        which is taken out of the show as it is, PX4 or the pilot flying it."""
        for k in flying:
            s = self.sessions[k]
            tel = s.telemetry
            short = self._battery_short(s, t)
            if (tel.battery_pct < LOW_BATTERY_PCT or short) and s.sysid not in self.low_battery:
                self.low_battery.add(s.sysid)
                # (at PX4's critical level its failsafe takes the drone out first: _battery_failsafe)
                swap = bool(short) and bool(self.spares) and self.auto_swap and tel.battery_pct > s.battery_critical_pct
                swap = swap and k not in self.ways and k not in self.exits
                if tel.battery_pct < LOW_BATTERY_PCT and not swap:
                    detail = f"battery {tel.battery_pct:.0f} % (below {LOW_BATTERY_PCT:.0f} %)"
                else:
                    detail = f"battery {tel.battery_pct:.0f} % will not last the show ({short})"
                    detail += "; it leaves for a spare" if swap else ""
                self.record.alerts.append(Alert("battery_low", detail, t, s.sysid))
                if swap:
                    self._spawn(self.swap(s.sysid))
            was, self.modes[s.sysid] = self.modes.get(s.sysid), tel.mode
            if was == "OFFBOARD" and tel.mode != was and tel.armed:
                self.record.alerts.append(Alert("left_offboard", f"left OFFBOARD, now {tel.mode}", t, s.sysid))
                if self.leg.kind == "show" and k not in self.ways:
                    self._take_out(k, hold=False)
                    if tel.mode == "HOLD" and tel.battery_pct <= s.battery_critical_pct:
                        self._spawn(self._battery_failsafe(k, t))

    def _battery_short(self, s: Session, t: float) -> str:
        """Why this drone's charge will not last the rest of the show, from its own use so far
        (at least BATTERY_WATCH_S of it) with PX4's low-battery reserve kept; "" if it will."""
        pct = s.telemetry.battery_pct
        t0, pct0 = self._charge.setdefault(s.sysid, (t, pct))
        if t - t0 < BATTERY_WATCH_S or not pct0 > pct or self.leg.kind != "show":
            return ""
        rate = (pct0 - pct) / (t - t0)
        left_s = self.leg.trajectory.duration_s - self.leg.state(t)[0]
        need = rate * left_s + BATTERY_RESERVE_PCT
        return f"{rate * 60:.1f} %/min for {left_s:.0f} s more needs {need:.0f} %" if pct < need else ""

    async def _report_return(self, s: Session, t: float, gone_s: float) -> None:
        """A drone heard from again: PX4's own failsafe has acted meanwhile, so say what it is doing."""
        await self.clock.sleep(1.2)  # its mode comes with the next HEARTBEAT (1 Hz)
        s.refresh_status()
        detail = f"link back after {gone_s:.1f} s, mode {s.telemetry.mode}"
        self.record.alerts.append(Alert("link_back", detail, t, s.sysid))

    def refresh_status(self) -> None:
        """Every drone's armed/mode/battery/GPS from MAVSDK's cache (no messages, no waiting)."""
        for s in self.sessions:
            s.refresh_status()

    def snapshot(self) -> list[DroneState]:
        """Every drone as the operator sees it now (positions in the show frame)."""
        h = self.show.frame.heading_deg
        slot_of = {self.sessions[k].sysid: j for k, j in self.slot.items()}
        ned = np.array([s.telemetry.pos_ned_m for s in self.sessions]).reshape(-1, 3)
        vel = ned_to_show(np.array([s.telemetry.vel_ned_mps for s in self.sessions]).reshape(-1, 3), h).tolist()
        origins = np.array([self.origin_show_m.get(k, np.zeros(3)) for k in range(len(self.sessions))]).reshape(-1, 3)
        planned = np.full((len(self.sessions), 3), np.nan)
        if self.t0 is not None and self.slot:
            flying = list(self.slot)
            planned[flying] = self.planned_kinematics(flying, self.clock.elapsed())[0]
        out = []
        for k, (s, pos) in enumerate(zip(self.sessions, (ned_to_show(ned, h) + origins).tolist())):
            t = s.telemetry
            out.append(
                DroneState(
                    s.sysid,
                    slot_of.get(s.sysid),
                    tuple(pos),
                    t.armed,
                    t.mode,
                    t.battery_pct,
                    t.gps_ok,
                    s.link_age_s(),
                    self.leds.get(s.sysid, (0, 0, 0)),
                    self.errors.get(s.sysid, float("nan")),
                    self._role(k),
                    tuple(planned[k].tolist()),
                    tuple(vel[k]),
                    t.gps_fix,
                    self.position_uncertainty_m(s),
                    self._left.get(k),
                )
            )
        return out

    def _role(self, k: int) -> str:
        if k in self.ways:
            return "joining" if self.ways[k].kind == "join" else "leaving"
        if k in self.exits:
            return "leaving"
        if self.sessions[k].sysid in self.lost:
            return "lost"
        if k in self.slot:
            return "show"
        if k in self.held:
            return "held"
        if not self.row or (k in self.spares and k not in self._spent):
            return "spare"  # (before the slots are taken, every drone stands by)
        return "out"

    def _idle_spares(self) -> list[int]:
        """Spares standing by, heard from, on the ground, with a battery for a show."""
        return [k for k, state in enumerate(self.snapshot()) if k in self.spares and spare_ready(state)]

    async def land_all(self) -> None:
        """Land every drone heard from where it is (the show's own end is already on the ground
        slots); a silent one would only time the command out."""
        self._stop_keeping()
        await asyncio.gather(*(s.action.land() for s in self._heard()), return_exceptions=True)

    def _heard(self, within_s: float = LINK_ALERT_S) -> list[Session]:
        """The sessions heard from within ``within_s`` (a silent drone's last state is only what it last said)."""
        return [s for s in self.sessions if s.link_age_s() <= within_s]

    def abort(self) -> None:
        """End the streaming loop at once; the caller then lands everyone where they are (``fly``
        does). The certified way down is ``abort_to_ground``."""
        self._abort.set()

    # --- ways out on the plan: pause, resume, abort to the ground -------------------------------

    def fly_leg(self, leg: Leg) -> None:
        """Fly ``leg`` from now on: ways out on show time take its warp (a pause or resume), and
        on a way down those its slots include come down from where their way out stopped."""
        self.leg = leg
        if leg.slot_rows is not None:
            # A drone left out of a way down (its link was lost when it was planned) is an obstacle
            # its column was kept clear for: taken out, held, brought straight down when heard.
            on_leg = set(leg.slot_rows.tolist())
            for k in [k for k, j in self.slot.items() if k not in self.ways and j not in on_leg]:
                self._take_out(k, hold=True)
        if leg.kind == "show":  # spares aloft and held drones flying out are on show time too: a pause stops them
            self.aloft = {k: replace(w, start_s=leg.start_s, warp=leg.warp) for k, w in self.aloft.items()}
            self.exits = {k: replace(w, start_s=leg.start_s, warp=leg.warp) for k, w in self.exits.items()}
        for k, leaving in list(self.ways.items()):
            if leaving.tau_offset_s > 0 and leg.kind == "show":
                previous = leg if leaving.kind == "leave" else leaving.previous
                if previous is not None and previous.kind == "aloft":  # (a spare yet to set off from its way aloft)
                    previous = replace(previous, start_s=leg.start_s, warp=leg.warp)
                self.ways[k] = replace(leaving, start_s=leg.start_s, warp=leg.warp, previous=previous)
            elif leaving.kind in ("leave", "join") and leaving.tau_offset_s > 0 and leg.kind == "abort":
                self.ways[k] = replace(leg, previous=leaving)

    def _last_seen_m(self, drones: list[int]) -> np.ndarray:
        """Where these drones last reported being (show frame): (len(drones), 3)."""
        ned = np.array([self.sessions[k].telemetry.pos_ned_m for k in drones]).reshape(-1, 3)
        origins = np.array([self.origin_show_m[k] for k in drones]).reshape(-1, 3)
        return ned_to_show(ned, self.show.frame.heading_deg) + origins

    async def recover(self, telemetry_s: float = 10.0) -> bool:
        """A GCS started again while drones are in the air (after losing the first one, PX4's
        offboard-loss failsafe holds them): read where each is, give each its slot from its home,
        and bring the airborne ones down on a certified way (``planner.descent``) from where they
        hover. Then ``stream`` flies it and ``finish`` disarms them. False if none is airborne."""
        deadline = self.clock.deadline(telemetry_s)
        while True:  # positions stream at once; home positions come when MAVSDK has asked for them
            homes = await self.homes_show_m()
            known = np.isfinite(homes).all() and all(s.telemetry.t for s in self.sessions)
            if known or deadline.passed():
                break
            await asyncio.sleep(0.2)
        await asyncio.gather(*(s.apply_show_params() for s in self.sessions))
        slot_of, _ = match_slots(homes, self.show.slots_m, [s.sysid for s in self.sessions])
        pos, origins = await self.locate()
        self.take_slots(slot_of, origins)
        airborne = [k for k in slot_of if pos[k, 2] > 0.5]  # (armed is known only from the next HEARTBEAT)
        if not airborne:
            return False
        descent = plan_descent(pos[airborne], self.show.slots_m, self.show.staging_lift_m, self.show.limits)
        self.slot = {k: slot_of[k] for k in airborne}
        dark = np.zeros((self.show.drones, 3), dtype=np.uint8)
        slots = np.array([slot_of[k] for k in airborne])
        self.leg = Leg(descent.trajectory, 0.0, slot_rows=slots, colors=dark, kind="abort")
        self._keep_first(airborne)
        await asyncio.gather(*(self.sessions[k].start_offboard() for k in airborne))
        self.clock.start_in(START_LEAD_S)
        self._event(
            0.0,
            f"recover: {len(airborne)} drones in the air taken over; way down certified "
            f"{descent.report.min_distance_m:.2f} m apart, {descent.duration_s:.1f} s",
        )
        return True

    # --- emergencies: each is a MAVSDK action, so it works on PX4 and on the simulator alike ---

    def _session(self, sysid: int) -> Session:
        for s in self.sessions:
            if s.sysid == sysid:
                return s
        raise InputError(f"no connected drone has system id {sysid}")

    def _raise(self, alert: Alert) -> None:
        self.record.alerts.append(alert)

    async def _inject(self, sysid: int, fault: str) -> None:
        await self._session(sysid).inject_failure(*FAULTS[fault])

    async def _kill(self, sysid: int) -> None:
        s = self._session(sysid)
        self.slot = {k: j for k, j in self.slot.items() if self.sessions[k] is not s}
        await s.action.kill()

    async def finish(self, timeout_s: float = 60.0) -> FlightRecord:
        """Land everyone and wait until all are disarmed: every end of a show comes here."""
        await self.land_all()
        await self._wait_disarmed(timeout_s)
        await self.lights_off()
        self.record.colours = self.colour_traces()
        return self.record

    async def lights_off(self) -> None:
        """Dark on the ground: PX4 holds an actuator light's last colour while prearmed. Sent
        twice, as nothing acknowledges it."""
        for _ in range(2):
            for s in self._heard():
                s.light_now(self.lights.channel(s.sysid), (0, 0, 0))
            await asyncio.sleep(0.2)

    async def _wait_disarmed(self, timeout_s: float = 60.0) -> None:
        """Until every drone heard from lately is disarmed (a silent one's "armed" is only the last
        thing it said; after SILENT_AT_END_S it is named in an alert instead of holding the end up).
        Lately, not this instant: a one-second stall of the telemetry under load once ended the wait
        with ten drones still coming down."""
        deadline = self.clock.deadline(timeout_s / self.clock.scale)  # show seconds: the landing is on sim time
        while not deadline.passed():
            self.refresh_status()
            heard = self._heard(SILENT_AT_END_S)
            if not any(s.telemetry.armed for s in heard):
                for s in self.sessions:
                    if s not in heard and s.telemetry.armed:
                        self.record.alerts.append(
                            Alert("silent_at_end", "not heard from at the end; it last said armed", None, s.sysid)
                        )
                return
            await asyncio.sleep(0.5)
        self.record.alerts.append(Alert("armed_at_end", "some drones were still armed when the flight ended"))

    async def close(self) -> None:
        self.planning.close()
        self._stop_keeping()
        for task in list(self._tasks):
            task.cancel()
        for s in self.sessions:
            s.stop_telemetry()
        for mavsdk in self.mavsdks:
            done = mavsdk.destroy()
            if asyncio.iscoroutine(done):
                await done
        self.mavsdks = []
