"""One drone over MAVSDK 4: connect, health, parameters, arm, offboard setpoints, LEDs, land.

A Session has no show logic; the Fleet drives many of them on one show clock.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
from mavsdk.asyncio.plugins.geofence import FenceType, GeofenceAsync, GeofenceData, GeofenceError, Point, Polygon
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync, TelemetryError

from fleet.clock import ShowClock
from fleet.lights import PREARM_ALWAYS, PWM_RANGE_US, LightChannel, function_name
from fleet.networks import DroneId
from fleet.position_source import FIX_NAMES, uncertainty_m
from fleet.vehicle_params import Requirement

GCS_SYSID, GCS_COMPID = 245, 190
MAV_CMD_DO_SET_ACTUATOR = 187
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6
MAV_RESULTS = ("accepted", "temporarily rejected", "denied", "unsupported", "failed", "in progress", "cancelled")
#: SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, type_mask: yaw rate ignored) with position,
#: velocity, acceleration and yaw, as MAVSDK's Offboard plugin sends it; a template, as json.dumps
#: costs three times as much and runs for every drone on every tick.
SETPOINT_JSON = (
    '{{"time_boot_ms":0,"target_system":{},"target_component":1,"coordinate_frame":1,"type_mask":2048,'
    '"x":{},"y":{},"z":{},"vx":{},"vy":{},"vz":{},"afx":{},"afy":{},"afz":{},"yaw":{},"yaw_rate":0}}'
)
#: Parameter and fence exchanges: tries, and the pause before the first retry (doubling after).
EXCHANGE_TRIES = 4
EXCHANGE_BACKOFF_S = 0.5
#: Output samples kept per drone (ACTUATOR_OUTPUT_STATUS): an hour at 10 Hz.
OUTPUT_SAMPLES = 36_000
#: PX4's GF_ACTION for each fence action a show may name (planner.geofence.FENCE_ACTIONS).
GF_ACTIONS = {"none": 0, "warn": 1, "hold": 2, "rtl": 3, "terminate": 4, "land": 5}

#: What a show needs from PX4's failsafes: on lost setpoints, hold where you stop (5). PX4's
#: default is RTL, a climb and a straight line home through the formation; Land (4) stacks drones
#: that share a column (bench/gcs_loss.py: 0.05 m apart on the ground), while Hold keeps them in the
#: air near their paths (no pair under the separation in the same runs) for a GCS started again to
#: bring down on a certified way (``dls fly --recover``). No GCS-loss action. On a battery gone
#: critical, land (2), never return (SITL's 3: the same climb and line home) nor only warn (the
#: firmware's 0: with the GCS gone it would hover until it falls); PX4 holds COM_FAIL_ACT_T first,
#: in which the GCS may take the drone over to fly it out of the show on a certified way.
SHOW_PARAMS_INT = {"COM_OBL_RC_ACT": 5, "NAV_DLL_ACT": 0, "COM_LOW_BAT_ACT": 2}
SHOW_PARAMS_FLOAT = {"COM_OF_LOSS_T": 1.0}
#: Streams the GCS does not use in flight, slowed from PX4's onboard-link defaults (ATTITUDE
#: 100 Hz, GLOBAL_POSITION_INT 50 Hz, ALTITUDE and VFR_HUD 10 Hz, GPS_RAW_INT 8 Hz,
#: EXTENDED_SYS_STATE 5 Hz): three quarters of each drone's traffic, which a fleet's radio link and
#: the GCS pay for. LOCAL_POSITION_NED keeps its rate (it measures the tracking error), SYS_STATUS
#: too (health); BATTERY_STATUS goes up from 0.5 to 1 Hz, so a sagging battery is seen in time.
SHOW_RATES_HZ = {
    "attitude_euler": 5.0,
    "position": 5.0,
    "altitude": 1.0,
    "fixedwing_metrics": 1.0,
    "gps_info": 1.0,
    "in_air": 1.0,
    "battery": 1.0,
}


class Patient:
    """A MAVSDK plugin whose calls are tried again when they time out: a parameter or fence
    exchange is a few request-reply rounds over a link that a fleet's preflight loads all at once
    (1,008 simulated drones on 2 cores: one exchange in ten timed out once). Other errors, and a
    last timeout, are raised as MAVSDK raised them."""

    def __init__(self, plugin, error: type[Exception], tries: int = EXCHANGE_TRIES) -> None:
        self.plugin, self._error, self._tries = plugin, error, tries

    def __getattr__(self, name: str):
        call = getattr(self.plugin, name)

        async def patiently(*args):
            for attempt in range(self._tries):
                try:
                    return await call(*args)
                except self._error as e:
                    if e.result.name != "TIMEOUT" or attempt == self._tries - 1:
                        raise
                await asyncio.sleep(EXCHANGE_BACKOFF_S * 2**attempt)

        return patiently


def native_plugin(async_plugin):
    """MAVSDK 4's synchronous plugin under one of its asyncio wrappers.

    The wrappers run every call on an executor thread and wake the event loop for every message;
    the streaming loop needs calls in place (setpoints and LED messages are only queued) and
    callbacks on MAVSDK's own thread. MAVSDK offers the synchronous plugins publicly
    (``mavsdk.plugins``) but no public way from an asyncio ``System`` to the native system they
    take, so this reads the wrapper's private ``_plugin``. If a MAVSDK release renames it, a
    session fails here, when it is made at connect, with this message, and never mid-show."""
    try:
        return async_plugin._plugin
    except AttributeError:
        import mavsdk

        raise RuntimeError(
            f"MAVSDK {getattr(mavsdk, '__version__', '?')}: {type(async_plugin).__name__} has no native plugin "
            "(_plugin); fleet/session.py needs updating for this MAVSDK, or install mavsdk 4.x as pyproject.toml pins"
        ) from None


class OffboardRefused(RuntimeError):
    """PX4 did not take OFFBOARD when asked directly (MAVSDK's plugin raises its OffboardError)."""


@dataclass
class Telemetry:
    """Latest position and velocity (local NED); ``t`` is the monotonic time the message arrived.
    Status (armed, mode, battery, GPS) is polled about once a second."""

    t: float = 0.0
    pos_ned_m: tuple[float, float, float] = (float("nan"),) * 3
    vel_ned_mps: tuple[float, float, float] = (float("nan"),) * 3
    armed: bool = False
    mode: str = ""
    battery_pct: float = float("nan")
    gps_ok: bool = False
    gps_fix: str = "no GPS"
    #: How far the true position may be from the estimate (m; fleet/position_source.py).
    position_uncertainty_m: float = float("inf")


class Session:
    def __init__(self, system, mav_sysid: int, network: int = 0, clock: ShowClock | None = None) -> None:
        """``mav_sysid``: the drone's MAVLink system id on its ``network``; ``sysid`` is its number
        in the show (fleet/networks.py), which names it everywhere above the wire. ``clock``: the
        fleet's (a slowed simulator's drones live on its show seconds)."""
        self.system, self.mav_sysid, self.network = system, mav_sysid, network
        self.sysid = DroneId(network, mav_sysid).number
        self.action, self.tel = ActionAsync(system), TelemetryAsync(system)
        self.offboard, self.direct = OffboardAsync(system), MavlinkDirectAsync(system)
        self.param = Patient(ParamAsync(system), ParamError)
        # Called in place from the streaming loop and MAVSDK's thread (see native_plugin).
        self._tel_now, self._offboard_now = native_plugin(self.tel), native_plugin(self.offboard)
        self._direct_now = native_plugin(self.direct)
        self.telemetry = Telemetry()
        self.spoolup_s = 1.0  # PX4's COM_SPOOLUP_TIME: after arming, no thrust for this long
        self.battery_critical_pct = 7.0  # PX4's BAT_CRIT_THR: below it, its battery failsafe acts
        self.failsafe_hold_s = 5.0  # PX4's COM_FAIL_ACT_T: its failsafes hold this long before acting
        self.clock = clock or ShowClock()
        #: Setpoints through MavlinkDirect instead of MAVSDK's Offboard plugin, which re-sends the
        #: last one every 50 ms of real time: at time scale 0.25 four times the show's own stream,
        #: all of it for the simulator to parse. A direct send costs about 4x the plugin's call
        #: (49 against 10 us, 20,000 calls each), so real-time fleets keep the plugin.
        self.direct_setpoints = False
        self._position_handle = None  # MAVSDK's subscription while telemetry is followed
        self._outputs_handle = None
        #: (arrival time, outputs) as PX4 reported them in ACTUATOR_OUTPUT_STATUS.
        self.outputs: deque[tuple[float, list[float]]] = deque(maxlen=OUTPUT_SAMPLES)
        #: The light's outputs' PWM range (µs), read at preflight: R, G, B minima and maxima.
        self.light_range_us = (np.full(3, PWM_RANGE_US[0]), np.full(3, PWM_RANGE_US[1]))

    async def hold_if_needed(self) -> str | None:
        """Put a disarmed drone in Hold unless it is there: after "Disarmed by landing" PX4 goes
        back to OFFBOARD, where without setpoints it cannot arm. Returns the mode it was in."""
        deadline = self.clock.deadline(3.0)  # the mode comes with PX4's 1 Hz HEARTBEAT
        self.refresh_status()
        while self.telemetry.mode in ("UNKNOWN", "") and not deadline.passed():
            await asyncio.sleep(0.2)
            self.refresh_status()
        if self.telemetry.armed or self.telemetry.mode in ("HOLD", "UNKNOWN", ""):
            return None
        was = self.telemetry.mode
        try:
            await self.action.hold()
        except Exception as exc:  # noqa: BLE001 - MAVSDK's ActionError; the arm check names it next
            return f"{was} (switching to HOLD failed: {exc})"
        return was

    async def wait_ready(self, timeout_s: float = 20.0) -> str | None:
        """None when armable with GPS and home; otherwise the reason, after ``timeout_s``."""
        deadline = self.clock.deadline(timeout_s)
        reason = "no health report"
        while not deadline.passed():
            h = await self.tel.health()
            if h.is_armable and h.is_global_position_ok and h.is_home_position_ok:
                return None
            reason = ", ".join(
                k
                for k, ok in (
                    ("not armable", h.is_armable),
                    ("no global position", h.is_global_position_ok),
                    ("no home", h.is_home_position_ok),
                )
                if not ok
            )
            await asyncio.sleep(0.2)
        return reason

    async def frame_fix(self) -> tuple[float, float, float, tuple[float, float, float]]:
        """Latitude, longitude, height above home and the local NED position, read together (the
        global position streams at 5 Hz during a show, the local one at 30 Hz)."""
        p = await self.tel.position()  # MAVSDK's latest value
        return p.latitude_deg, p.longitude_deg, p.relative_altitude_m, self.telemetry.pos_ned_m

    async def home_latlon(self) -> tuple[float, float]:
        home = await self.tel.home()
        return home.latitude_deg, home.longitude_deg

    async def apply_show_params(self, motion: list[Requirement] = ()) -> list[str]:
        """Set the failsafe parameters a show needs, and the motion limits it needs where the
        drone's are short of them (``motion``), reading each back; problems as sentences."""
        problems = []
        for req in motion:
            try:
                current = await self.param.get_param_float(req.name)
                if req.met_by(current):
                    continue
                if (why := req.problem()) is not None:
                    problems.append(f"{why} (it is {current:g})")
                    continue
                await self.param.set_param_float(req.name, req.value)
                got = await self.param.get_param_float(req.name)
            except ParamError as e:
                problems.append(f"{req.name} could not be read or set ({e.result.name})")
                continue
            if not req.met_by(got):
                problems.append(f"{req.name} reads back {got:g} after setting {req.value:g}")
        try:
            self.spoolup_s = await self.param.get_param_float("COM_SPOOLUP_TIME")
            self.battery_critical_pct = 100.0 * await self.param.get_param_float("BAT_CRIT_THR")
            self.failsafe_hold_s = await self.param.get_param_float("COM_FAIL_ACT_T")
        except ParamError:
            pass
        for name, value in {**SHOW_PARAMS_INT, **SHOW_PARAMS_FLOAT}.items():
            integer = name in SHOW_PARAMS_INT
            try:
                await (self.param.set_param_int if integer else self.param.set_param_float)(name, value)
                got = await (self.param.get_param_int if integer else self.param.get_param_float)(name)
            except ParamError as e:  # a timeout or refusal is this drone's problem, named with it
                problems.append(f"setting {name} failed ({e.result.name})")
                continue
            if abs(got - value) > 1e-6:
                problems.append(f"{name} reads back {got}, expected {value}")
        return problems

    async def upload_fence(
        self, polygons_latlon: list, inclusion: list[bool], ceiling_m: float, action: str
    ) -> list[str]:
        """PX4's own fence, the last layer and independent of the GCS: the show's polygons, its
        ceiling (``GF_MAX_VER_DIST``, above home) and what to do on a breach (``GF_ACTION``), each
        set and read back. Problems as sentences."""
        kinds = {True: FenceType.INCLUSION, False: FenceType.EXCLUSION}
        fence = GeofenceData(
            [
                Polygon([Point(float(lat), float(lon)) for lat, lon in poly], kinds[bool(inside)])
                for poly, inside in zip(polygons_latlon, inclusion)
            ],
            [],
        )
        try:
            await Patient(GeofenceAsync(self.system), GeofenceError).upload_geofence(fence)
        except GeofenceError as e:
            return [f"the geofence upload failed ({e.result.name})"]
        problems = []
        for name, value, integer in (("GF_ACTION", GF_ACTIONS[action], True), ("GF_MAX_VER_DIST", ceiling_m, False)):
            try:
                await (self.param.set_param_int if integer else self.param.set_param_float)(name, value)
                got = await (self.param.get_param_int if integer else self.param.get_param_float)(name)
            except ParamError as e:
                problems.append(f"setting {name} failed ({e.result.name})")
                continue
            if abs(got - value) > 1e-3:
                problems.append(f"{name} reads back {got:g}, expected {value:g}")
        return problems

    async def apply_show_rates(self) -> None:
        """Slow the streams a show does not need; a drone that refuses keeps its rates (only the
        link's load depends on it)."""
        for name, hz in SHOW_RATES_HZ.items():
            try:
                await getattr(self.tel, f"set_rate_{name}")(hz)
            except TelemetryError:
                pass

    def start_telemetry(self) -> None:
        """Follow the position stream. MAVSDK calls ``store`` on its own thread and it only keeps
        the latest values (``telemetry.t``: when the message arrived, so its age is the link's).
        The asyncio wrapper woke the event loop for every message instead: 750 wake-ups a second
        for 50 drones, in the loop that must tick the setpoints on time."""

        real = self.clock.real

        def store(pv, _user_data) -> None:
            t = self.telemetry
            t.pos_ned_m = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
            t.vel_ned_mps = (pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s)
            t.t = real()

        self._position_handle = self._tel_now.subscribe_position_velocity_ned(store)

    def stop_telemetry(self) -> None:
        if self._position_handle is not None:
            self._tel_now.unsubscribe_position_velocity_ned(self._position_handle)
            self._position_handle = None
        if self._outputs_handle is not None:
            self._tel_now.unsubscribe_actuator_output_status(self._outputs_handle)
            self._outputs_handle = None

    async def prepare_lights(self, channel: LightChannel) -> list[str]:
        """An ``actuator`` light needs its three outputs on the actuator-set functions (assigned
        here where an output is Disabled and ``channel.assign``; one in use is never taken),
        COM_PREARM_MODE "Always" so it shows on the ground too, and PX4 reporting its outputs.
        Problems as sentences, each with its fix."""
        if channel.kind != "actuator":
            return []
        problems = []
        for colour, (name, wanted) in zip(("red", "green", "blue"), channel.function_params()):
            try:
                got = await self.param.get_param_int(name)
                if got == 0 and channel.assign:
                    await self.param.set_param_int(name, wanted)
                    got = await self.param.get_param_int(name)
            except ParamError as e:
                problems.append(
                    f"{name} could not be read or set ({e.result.name}); name the light's output driver "
                    "(lights.driver) and outputs (lights.outputs) as this drone has them"
                )
                continue
            if got != wanted:
                fix = (
                    "free that output or choose others with lights.outputs"
                    if got
                    else f"set it to {wanted}, or let dls assign Disabled outputs (lights.assign = true)"
                )
                problems.append(
                    f"{name} is {got} ({function_name(got)}), the light's {colour} needs {wanted} "
                    f"({function_name(wanted)}); {fix}"
                )
        self.light_range_us = await self._output_range(channel)
        try:
            await self.param.set_param_int("COM_PREARM_MODE", PREARM_ALWAYS)
            if (got := await self.param.get_param_int("COM_PREARM_MODE")) != PREARM_ALWAYS:
                problems.append(f"COM_PREARM_MODE reads back {got} after setting {PREARM_ALWAYS}")
        except ParamError as e:
            problems.append(
                f"setting COM_PREARM_MODE failed ({e.result.name}); the light would stay dark on the ground"
            )
        if channel.feedback_hz > 0:
            try:
                await self.tel.set_rate_actuator_output_status(channel.feedback_hz)
            except TelemetryError:
                pass  # the report then has no flown colours for this drone; the show is not affected
            self.follow_outputs()
        return problems

    def light_outputs_us(self, channel: LightChannel, since_s: float) -> np.ndarray | None:
        """The light's outputs (µs, R G B) as PX4 last reported them after ``since_s`` (the clock's
        real time), or None if it has not reported since."""
        if not self.outputs or self.outputs[-1][0] <= since_s:
            return None
        outputs = self.outputs[-1][1]
        return np.array([outputs[o - 1] if o - 1 < len(outputs) else math.nan for o in channel.outputs])

    async def _output_range(self, channel: LightChannel) -> tuple[np.ndarray, np.ndarray]:
        """The light outputs' MIN and MAX (µs). A driver without them (SITL's simulated outputs,
        fixed at PWM_RANGE_US) is found out by its first output alone: each missing parameter
        costs MAVSDK's retries (and only MAVSDK's: a missing parameter is a timeout too)."""
        lo, hi = [], []
        for o in channel.outputs:
            try:
                lo.append(float(await self.param.plugin.get_param_int(f"{channel.driver}_MIN{o}")))
                hi.append(float(await self.param.plugin.get_param_int(f"{channel.driver}_MAX{o}")))
            except ParamError:
                return np.full(3, PWM_RANGE_US[0]), np.full(3, PWM_RANGE_US[1])
        return np.array(lo), np.array(hi)

    def follow_outputs(self) -> None:
        """Keep what PX4 reports of its outputs, on MAVSDK's thread (as ``start_telemetry``)."""
        if self._outputs_handle is not None:
            return

        real = self.clock.real

        def store(status, _user_data) -> None:
            self.outputs.append((real(), list(status.actuator)))

        self._outputs_handle = self._tel_now.subscribe_actuator_output_status(store)

    def refresh_status(self) -> None:
        """Armed, mode, battery, GPS fix and accuracy: MAVSDK's latest values, read from its cache in place (no
        message is sent, so no executor round trip is needed)."""
        tel, t = self._tel_now, self.telemetry
        t.armed = bool(tel.armed())
        mode = tel.flight_mode()
        t.mode = getattr(mode, "name", str(mode))  # an IntEnum: str() would give its number
        t.battery_pct = float(tel.battery().remaining_percent)
        t.gps_ok = bool(tel.health().is_global_position_ok)
        fix, raw = int(tel.gps_info().fix_type), tel.raw_gps()
        t.gps_fix = FIX_NAMES.get(fix, f"fix {fix}")
        t.position_uncertainty_m = uncertainty_m(fix, raw.horizontal_uncertainty_m, raw.vertical_uncertainty_m)

    def link_age_s(self) -> float:
        """Show seconds (the drone's own, for a slowed simulator) since its last position message."""
        return self.clock.age_s(self.telemetry.t) if self.telemetry.t else float("inf")

    @staticmethod
    def _setpoint_args(pos, vel, acc, yaw_deg: float):
        return (
            PositionNedYaw(float(pos[0]), float(pos[1]), float(pos[2]), yaw_deg),
            VelocityNedYaw(float(vel[0]), float(vel[1]), float(vel[2]), yaw_deg),
            AccelerationNed(float(acc[0]), float(acc[1]), float(acc[2])),
        )

    def setpoint_now(self, pos, vel, acc, yaw_deg: float = 0.0) -> None:
        """A position, velocity and acceleration setpoint (local NED), called in place: MAVSDK only
        queues the message, so the streaming loop can do this for every drone without a thread hop
        each (the asyncio wrapper's executor round trip cost about 1.5 % of a core per drone at 20 Hz)."""
        if self.direct_setpoints:
            fields = SETPOINT_JSON.format(self.mav_sysid, *map(float, (*pos, *vel, *acc)), math.radians(yaw_deg))
            self._direct_now.send_message(
                MavlinkMessage("SET_POSITION_TARGET_LOCAL_NED", GCS_SYSID, GCS_COMPID, self.mav_sysid, 1, fields)
            )
        else:
            self._offboard_now.set_position_velocity_acceleration_ned(*self._setpoint_args(pos, vel, acc, yaw_deg))

    async def hold(self) -> None:
        """PX4's Hold, and no more setpoints from MAVSDK: its Offboard plugin repeats the last one
        at 20 Hz until stopped, and stops by itself only on a HEARTBEAT out of OFFBOARD, which a
        silent drone never sends (it would be repeated to it for the rest of the flight)."""
        if self.direct_setpoints:
            await self.action.hold()
        else:
            await self.offboard.stop()  # (stops the repeating, then asks for Hold)

    async def inject_failure(self, unit: str, kind: str, instance: int) -> None:
        """A fault through PX4's own failure injection (MAV_CMD_INJECT_FAILURE; MAVSDK's failure
        unit and type by name), allowed first: PX4 refuses it without SYS_FAILURE_EN."""
        await Patient(self.param, ParamError).set_param_int("SYS_FAILURE_EN", 1)
        await FailureAsync(self.system).inject(FailureUnit[unit], FailureType[kind], instance)

    async def start_offboard(self) -> None:
        """OFFBOARD, on setpoints already sent (PX4 refuses it without recent ones). With direct
        setpoints the Offboard plugin knows none, so the mode is asked for as it would (DO_SET_MODE,
        MAVSDK retrying until PX4 acknowledges)."""
        if not self.direct_setpoints:
            await self.offboard.start()
            return
        params = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_CUSTOM_MAIN_MODE_OFFBOARD, 0, 0, 0, 0, 0)
        ack = await self.direct.send_command(self._command_message(MAV_CMD_DO_SET_MODE, params))
        result = json.loads(ack.fields_json).get("result", 4)
        if result != 0:
            why = MAV_RESULTS[result] if 0 <= result < len(MAV_RESULTS) else f"result {result}"
            raise OffboardRefused(f"drone {self.sysid}: OFFBOARD {why}")

    def light_now(self, channel: LightChannel, rgb) -> None:
        """The colour on the drone's light, called in place: one DO_SET_ACTUATOR for all three
        outputs, or LED_CONTROL. Neither waits for an acknowledgement (a lost one is mended by
        the next send)."""
        if channel.kind == "actuator":
            # JSON null is NaN in MAVSDK's MavlinkDirect (JSON has no NaN): that set stays as it is.
            self._direct_now.send_message(self._command_message(MAV_CMD_DO_SET_ACTUATOR, channel.command(rgb)))
        elif channel.kind == "led-control":
            self.led_now(rgb)

    def _command_message(self, command: int, params) -> MavlinkMessage:
        fields = {"target_system": self.mav_sysid, "target_component": 1, "command": command, "confirmation": 0}
        fields |= {f"param{n}": p for n, p in enumerate(params, start=1)}
        return MavlinkMessage("COMMAND_LONG", GCS_SYSID, GCS_COMPID, self.mav_sysid, 1, json.dumps(fields))

    def _led_message(self, rgb) -> MavlinkMessage:
        fields = {
            "target_system": self.mav_sysid,
            "target_component": 1,
            "instance": 0,
            "pattern": 255,
            "custom_len": 3,
            "custom_bytes": [int(rgb[0]), int(rgb[1]), int(rgb[2])] + [0] * 21,
        }
        return MavlinkMessage("LED_CONTROL", GCS_SYSID, GCS_COMPID, self.mav_sysid, 1, json.dumps(fields))

    def led_now(self, rgb) -> None:
        """LED_CONTROL (ardupilotmega #186, pattern 255 = custom RGB) through MavlinkDirect, called in
        place (MAVSDK only queues the message)."""
        self._direct_now.send_message(self._led_message(rgb))
