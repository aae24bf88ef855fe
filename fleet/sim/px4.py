"""PX4-like vehicles on the wire: one UDP socket per vehicle, MAVLink 2, what MAVSDK relies on.

Vehicle i has system id i+1, component 1. It answers the GCS at whatever address last wrote to
it (PX4 SITL's API link writes to 14540+i first; ``remote_ports`` does that here too). Behaviour
follows the recorded PX4 session in ../shared/data/px4/: custom modes in HEARTBEAT at 1 Hz only,
COMMAND_ACK for every command, parameters packed bytewise, offboard needing a recent setpoint,
the offboard-loss failsafe after COM_OF_LOSS_T, STATUSTEXT at once.

Lights as PX4 drives them: 16 PWM outputs with PX4's functions (PWM_MAIN_FUNCn; motors on 1-4),
MAV_CMD_DO_SET_ACTUATOR for the actuator sets, outputs live while armed or prearmed
(COM_PREARM_MODE 2) and at their disarmed value otherwise, reported in ACTUATOR_OUTPUT_STATUS
when asked for. Each vehicle's RGB LED driver is wired to outputs 5, 6, 7 (MIN..MAX is off..full).
LED_CONTROL (ardupilotmega dialect, pattern 255), as an onboard consumer would take it, sets the
light too; the light is echoed as NAMED_VALUE_INT "LED_RGB" (0xRRGGBB).

Positions as PX4 knows them: each vehicle's estimate is its true position plus an error that
wanders (a first-order Gauss-Markov process) with the size its GPS gives it; PX4 flies its
estimate to the setpoint, so the error moves the vehicle, unseen by the GCS. The fix type and the
accuracy (GPS_RAW_INT h_acc, v_acc) are reported as PX4 reports its receiver's.
"""

from __future__ import annotations

import math
import random
import selectors
import socket
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from fleet.sim.dynamics import G, Quadrotors
from fleet.vehicle_params import PX4_VELOCITY_DEFAULTS
from planner.frame import Frame
from planner.geodesy import EARTH_RADIUS_M

# PX4 main modes and AUTO sub-modes (custom_mode = main << 16 | sub << 24).
MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
READY, TAKEOFF, LOITER, MISSION, RTL, LAND = 1, 2, 3, 4, 5, 6
SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
)
PREARM = mav.MAV_SYS_STATUS_PREARM_CHECK
ACCEPTED, DENIED, UNSUPPORTED, FAILED = (
    mav.MAV_RESULT_ACCEPTED,
    mav.MAV_RESULT_DENIED,
    mav.MAV_RESULT_UNSUPPORTED,
    mav.MAV_RESULT_FAILED,
)

#: PWM outputs (pwm_out_sim's 16), their range and disarmed value (PWMSim's fixed ones, no parameters).
OUTPUTS = 16
PWM_MIN_US, PWM_MAX_US, PWM_DISARMED_US = 1000, 2000, 900
#: PX4's ramp of outputs from disarmed to commanded after arming (unless prearmed), and the outputs
#: the simulated LED driver's R, G, B inputs are wired to.
OUTPUT_RAMP_S = 0.5
LED_OUTPUTS = (5, 6, 7)
#: Parameters PX4 has and shows care about: name -> (default, is_integer).
PARAMS = {
    "MIS_TAKEOFF_ALT": (2.5, False),
    "COM_OF_LOSS_T": (1.0, False),
    "COM_OBL_RC_ACT": (0, True),
    "NAV_DLL_ACT": (0, True),
    "GF_ACTION": (2, True),
    "GF_MAX_HOR_DIST": (0.0, False),
    "GF_MAX_VER_DIST": (0.0, False),
    **{name: (value, False) for name, value in PX4_VELOCITY_DEFAULTS.items()},
    "MPC_ACC_HOR": (3.0, False),
    "MPC_ACC_UP_MAX": (4.0, False),
    "MPC_ACC_DOWN_MAX": (3.0, False),
    "MPC_JERK_MAX": (8.0, False),
    "MPC_TKO_RAMP_T": (3.0, False),
    "MPC_TKO_SPEED": (1.5, False),
    "MPC_Z_VEL_P_ACC": (4.0, False),
    "COM_SPOOLUP_TIME": (1.0, False),
    "SYS_FAILURE_EN": (0, True),
    "COM_DISARM_LAND": (2.0, False),
    "RTL_RETURN_ALT": (4.0, False),
    "MPC_LAND_SPEED": (0.7, False),
    "COM_RC_IN_MODE": (1, True),
    "COM_FAIL_ACT_T": (5.0, False),
    "BAT_LOW_THR": (0.15, False),
    "BAT_CRIT_THR": (0.07, False),
    "BAT_EMERGEN_THR": (0.05, False),
    "COM_LOW_BAT_ACT": (3, True),  # (SITL's rcS; the firmware's own default is 0, warning only)
    "COM_PREARM_MODE": (0, True),
    # SIH's airframe puts the four motors on the first outputs; the rest are Disabled.
    **{f"PWM_MAIN_FUNC{n}": (100 + n if n <= 4 else 0, True) for n in range(1, OUTPUTS + 1)},
}
#: PX4's battery warning levels (battery_status_s::WARNING_*), as its messages name them.
BATTERY_LEVELS = ("", "Low", "Critical", "Emergency")
#: PX4's takeoff handling (mc_pos_control's TakeoffHandling), in order.
DISARMED, SPOOLUP, READY_FOR_TAKEOFF, RAMPUP, FLIGHT = range(5)
#: How long a vehicle rests on the ground before PX4's land detector calls it landed.
LANDED_AFTER_S = 1.0

#: Default stream rates on PX4's onboard (API) link, Hz.
STREAMS = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 50.0,
    "ATTITUDE": 100.0,
    "GPS_RAW_INT": 8.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
    "ALTITUDE": 10.0,
    "VFR_HUD": 10.0,
    "NAMED_VALUE_INT": 1.0,
    "ACTUATOR_OUTPUT_STATUS": 0.0,  # only when asked for (SET_MESSAGE_INTERVAL)
}
MSG_IDS = {
    "HEARTBEAT": 0,
    "SYS_STATUS": 1,
    "GPS_RAW_INT": 24,
    "ATTITUDE": 30,
    "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33,
    "VFR_HUD": 74,
    "ALTITUDE": 141,
    "BATTERY_STATUS": 147,
    "HOME_POSITION": 242,
    "EXTENDED_SYS_STATE": 245,
    "NAMED_VALUE_INT": 252,
    "ACTUATOR_OUTPUT_STATUS": 375,
}
PING_ID, PING_CRC_EXTRA = mav.MAVLink_ping_message.id, bytes((mav.MAVLink_ping_message.crc_extra,))
CONTROL_HZ = 50.0
#: The longest the simulator waits for a datagram when nothing is due (so that it sees stop()).
IDLE_MAX_S = 0.02
#: Correlation time of the heading estimate's wander (s).
HEADING_TAU_S = 20.0
#: Streams that carry the vehicle's position (its estimate).
POSITION_STREAMS = {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "ALTITUDE", "VFR_HUD"}


@dataclass(frozen=True)
class GpsQuality:
    """A receiver's fix as PX4 reports it (GPS_RAW_INT fix_type, h_acc, v_acc) and how far the
    estimate it gives wanders from the truth (standard deviation per axis, correlation time)."""

    fix_type: int
    h_acc_m: float
    v_acc_m: float
    wander_h_m: float
    wander_v_m: float
    wander_tau_s: float = 2.0
    #: How far the heading estimate wanders (standard deviation, degrees; correlation 20 s).
    heading_wander_deg: float = 1.0


#: RTK fixed (show drones fly on it); RTK float; a plain 3D fix as PX4 SITL's simulated GPS gives
#: it (sensor_gps_sim: eph 0.9 m, epv 1.78 m reported, white noise of 0.2 m horizontally and 0.5 m
#: vertically, which PX4's estimator smooths into a wander of roughly the sizes below), with SIH's
#: heading estimate, measured 10-26 degrees off its truth over a 43 s flight.
GPS_QUALITY = {
    "rtk": GpsQuality(mav.GPS_FIX_TYPE_RTK_FIXED, 0.02, 0.03, 0.01, 0.015),
    "float": GpsQuality(mav.GPS_FIX_TYPE_RTK_FLOAT, 0.3, 0.5, 0.1, 0.15),
    "3d": GpsQuality(mav.GPS_FIX_TYPE_3D_FIX, 0.9, 1.78, 0.15, 0.25, heading_wander_deg=10.0),
}
#: Flight-log rows kept per vehicle: an hour at the control rate.
LOG_ROWS = int(CONTROL_HZ * 3600)


def _float32_homes(homes_ned_m: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """Where vehicles asked to stand at ``homes_ned_m`` really stand: PX4 SITL takes its home as
    float32 parameters (SIH_LOC_LAT0/LON0), which puts it up to about 0.2 m off."""
    lat0, lon0, _ = origin
    coslat = math.cos(math.radians(lat0))
    lat = np.float32(lat0 + np.degrees(homes_ned_m[:, 0] / EARTH_RADIUS_M)).astype(float)
    lon = np.float32(lon0 + np.degrees(homes_ned_m[:, 1] / (EARTH_RADIUS_M * coslat))).astype(float)
    out = homes_ned_m.copy()
    out[:, 0] = np.radians(lat - lat0) * EARTH_RADIUS_M
    out[:, 1] = np.radians(lon - lon0) * EARTH_RADIUS_M * coslat
    return out


def _pack_param(value: float, integer: bool) -> float:
    return struct.unpack("<f", struct.pack("<i", int(value)))[0] if integer else float(value)


def _unpack_param(raw: float, integer: bool) -> float:
    return struct.unpack("<i", struct.pack("<f", raw))[0] if integer else raw


@dataclass
class Impairment:
    """Test-side link trouble for one vehicle: random loss, one-way latency, a full outage."""

    loss: float = 0.0
    latency_s: float = 0.0
    outage_until: float = 0.0


@dataclass
class LogRow:
    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    setpoint_ned_m: tuple[float, float, float]
    mode: str
    armed: bool
    led_rgb: tuple[int, int, int]


@dataclass
class Vehicle:
    index: int
    sock: socket.socket
    remote: tuple[str, int] | None
    params: dict[str, float] = field(default_factory=lambda: {k: float(v) for k, (v, _) in PARAMS.items()})
    main: int = AUTO
    sub: int = LOITER
    #: The mode the user last chose (DO_SET_MODE): PX4 goes back to it after "Disarmed by landing".
    user_mode: tuple[int, int] = (AUTO, LOITER)
    takeoff: int = DISARMED
    armed_at: float = 0.0
    ramp_progress: float = 0.0
    ground_since: float | None = None
    led: tuple[int, int, int] = (0, 0, 0)
    #: What LED_CONTROL last set (an onboard consumer's colour, shown while no output drives the light).
    led_control: tuple[int, int, int] = (0, 0, 0)
    #: PX4's actuator sets 1-6 (DO_SET_ACTUATOR), NaN until set.
    actuator_set: list = field(default_factory=lambda: [math.nan] * 6)
    #: The output functions the mixer runs (PWM_MAIN_FUNC1..16 as it last took them, see
    #: take_functions).
    functions: list = field(
        default_factory=lambda: [int(PARAMS[f"PWM_MAIN_FUNC{n}"][0]) for n in range(1, OUTPUTS + 1)]
    )
    lights_armed: bool | None = None  # once an actuator set is given: armed when the light was last worked out
    last_setpoint: float = -1e9
    #: Offboard setpoints received, and the sim times of the first and the last.
    setpoints: int = 0
    setpoints_span_s: tuple[float, float] = (float("nan"), float("nan"))
    offboard_sp: tuple | None = None
    offboard_since: float = 0.0
    failsafe: bool = False
    landed_since: float | None = None
    sysid: int = 1  # on its network (a fleet of more vehicles than ids runs several networks)
    hold_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    home_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rtl_phase: int = 0
    gps_ok: bool = True
    #: The receiver's fix (GPS_QUALITY); MAV_CMD_INJECT_FAILURE "wrong" on the GPS loses RTK.
    gps: str = "rtk"
    battery_override: float | None = None
    #: The battery warning level PX4's failsafe has acted on (BATTERY_LEVELS' index), and the
    #: failsafe action waiting out COM_FAIL_ACT_T in Hold: (sim time it acts, (main, sub) mode).
    battery_level: int = 0
    failsafe_due: tuple[float, tuple[int, int]] | None = None
    #: A fly-away in OFFBOARD (NED m/s, from sim time ``flyaway_t0``): the setpoints it flies drift
    #: off the GCS's at this speed, as when its position feed goes wrong; PX4's own modes (Hold,
    #: Land) are not affected, so they stop it.
    flyaway_mps: np.ndarray | None = None
    flyaway_t0: float = 0.0
    link_lost: bool = False
    #: Datagrams that reached its socket, dropped by an impairment or not (what the GCS still sends it).
    datagrams_in: int = 0
    fence: list = field(default_factory=list)
    fence_upload: list | None = None
    fence_breached_at_s: float | None = None  # simulator time its fence acted, if it did
    fence_capacity: int = 1000  # fence items it can store (a test may make it refuse a fence)
    next_send: dict = field(default_factory=dict)
    interval: dict = field(default_factory=lambda: dict(STREAMS))
    impairment: Impairment = field(default_factory=Impairment)
    delayed: list = field(default_factory=list)
    log: deque = field(default_factory=lambda: deque(maxlen=LOG_ROWS))
    texts: list = field(default_factory=list)

    @property
    def fence_breached(self) -> bool:
        return self.fence_breached_at_s is not None

    @property
    def mode_name(self) -> str:
        if self.main == AUTO:
            return {
                READY: "READY",
                TAKEOFF: "TAKEOFF",
                LOITER: "HOLD",
                MISSION: "MISSION",
                RTL: "RTL",
                LAND: "LAND",
            }.get(self.sub, "AUTO")
        return {OFFBOARD: "OFFBOARD", POSCTL: "POSCTL", ALTCTL: "ALTCTL", MANUAL: "MANUAL"}.get(
            self.main, str(self.main)
        )


class SimFleet:
    """N PX4-like vehicles in one process, stepping 6-DOF dynamics in real time (or ``speed`` x)."""

    def __init__(
        self,
        n: int,
        bind_ports: list[int] | None = None,
        remote_ports: list[int] | None = None,
        origin: tuple[float, float, float] = Frame().origin,
        spacing_m: float = 3.0,
        speed: float = 1.0,
        stream_scale: float = 1.0,
        host: str = "127.0.0.1",
        seed: int = 0,
        homes_ned_m: np.ndarray | None = None,
        sysids: list[int] | None = None,
        flight_log: bool = True,
        gps: str = "rtk",
    ) -> None:
        """``homes_ned_m`` (N, 3): where the vehicles stand, north/east/down from ``origin``
        (default: a grid ``spacing_m`` apart). Like PX4, each reports LOCAL_POSITION_NED and takes
        setpoints relative to its own home. Vehicle i has system id ``sysids[i]`` (default i + 1), so one
        large fleet can run as several SimFleets in several processes. ``gps``: every vehicle's fix
        (a key of GPS_QUALITY)."""
        self.n, self.speed, self.origin, self.host = n, speed, origin, host
        #: Each vehicle's log at CONTROL_HZ (the truth tests compare with); a simulator in a process
        #: of its own has nobody to read it, and 50 vehicles' logs grew by 1 MB a show second.
        self.flight_log = flight_log
        self.gps = gps
        self.sysids = list(sysids) if sysids is not None else list(range(1, n + 1))
        self.dyn = Quadrotors(n)
        if homes_ned_m is None:
            cols = math.ceil(math.sqrt(n))
            k = np.arange(n)
            homes_ned_m = np.column_stack([(k // cols) * spacing_m, (k % cols) * spacing_m, np.zeros(n)])
        self.dyn.pos[:] = _float32_homes(np.asarray(homes_ned_m, dtype=float), origin)
        # PX4's local frame starts where its estimator did (at boot); its home moves to where it
        # stands at every arming.
        self.local_origin = self.dyn.pos.copy()
        self.rng = random.Random(seed)
        #: Each vehicle's estimate minus its true position (NED m): what PX4 believes is off by it.
        self.estimate_error = np.zeros((n, 3))
        #: The steady part of that error (a barometer's or receiver's offset), which the wander
        #: moves about: PX4 SITL's height estimate rose 0.25-0.5 m while its drones stood armed.
        self.estimate_bias = np.zeros((n, 3))
        self._params_read_s = -1  # the whole second of sim time the mixers last read their parameters
        self._wander_rng = np.random.default_rng(seed)
        self._wander_of: tuple = ()  # the fixes (and step) the wander's coefficients are for
        # The heading wanders from boot: a fleet starts with its stationary spread.
        self.dyn.heading_error[:] = np.radians(GPS_QUALITY[gps].heading_wander_deg) * self._wander_rng.standard_normal(
            n
        )
        self.sel = selectors.DefaultSelector()
        self.vehicles: list[Vehicle] = []
        # The HEARTBEAT keeps 1 Hz of real time in a slowed simulator: MAVSDK, on real time, takes
        # a system whose heartbeats stop for 3 s for gone (at speed 0.1 every one of them was).
        heartbeat_hz = STREAMS["HEARTBEAT"] / min(speed, 1.0)
        for i in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, bind_ports[i] if bind_ports else 0))
            s.setblocking(False)
            remote = (host, remote_ports[i]) if remote_ports else None
            v = Vehicle(i, s, remote, sysid=self.sysids[i], gps=gps)
            for name, hz in STREAMS.items():
                v.interval[name] = hz * stream_scale if name != "HEARTBEAT" else heartbeat_hz
            v.hold_ned = self.local_origin[i].copy()
            v.home_ned = self.local_origin[i].copy()
            self.vehicles.append(v)
            self.sel.register(s, selectors.EVENT_READ, v)
        self.mavs = [mav.MAVLink(None, srcSystem=i, srcComponent=1) for i in self.sysids]
        for m in self.mavs:
            m.robust_parsing = True
        self.parsers = [mav.MAVLink(None, srcSystem=i, srcComponent=1) for i in self.sysids]
        for p in self.parsers:
            p.robust_parsing = True
        self.t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.lock = threading.Lock()
        self.bad_packets = 0
        self._next_due = 0.0  # sim time of the next telemetry message due on any vehicle
        self._delayed_due = float("inf")  # wall time of the next delayed datagram due on any vehicle

    # --- public ------------------------------------------------------------------------------

    @property
    def endpoints(self) -> list[tuple[int, int]]:
        """(system id, local UDP port) of each vehicle: a GCS reaches vehicle i at that port."""
        return [(v.sysid, v.sock.getsockname()[1]) for v in self.vehicles]

    def now(self) -> float:
        return self.dyn.t

    def start(self) -> SimFleet:
        # Compile (or load from numba's cache) the dynamics before answering anyone: the first
        # compile after an install takes seconds, which a GCS connecting then would take for silence.
        Quadrotors(1).step(0)
        self._thread = threading.Thread(target=self.run, name="sim-fleet", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=5)
        for v in self.vehicles:
            self.sel.unregister(v.sock)
            v.sock.close()

    def __enter__(self) -> SimFleet:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def run(self) -> None:
        control_dt = 1.0 / CONTROL_HZ
        physics_per_control = max(1, round(control_dt / self.dyn.dt))
        wall0 = time.monotonic()
        sim0 = self.dyn.t
        while not self._stop.is_set():
            # Wait for datagrams until the next control step or delayed datagram is due (streams go
            # out on control steps, as they run on simulated time): a fixed short wait cost a
            # slowed simulator most of its CPU in wake-ups with nothing to do.
            step_wall = wall0 + (self.dyn.t + control_dt - sim0) / self.speed
            wait = min(step_wall, self._delayed_due) - time.monotonic()
            self._receive(timeout=min(IDLE_MAX_S, max(0.0, wait)))
            target = sim0 + (time.monotonic() - wall0) * self.speed
            while self.dyn.t + control_dt <= target and not self._stop.is_set():
                with self.lock:
                    self._control()
                    self.dyn.step(physics_per_control)
                    self._log()
                self._receive(timeout=0.0)
            with self.lock:
                self._streams()
                self._flush_delayed()

    # --- wire --------------------------------------------------------------------------------

    def _send(self, v: Vehicle, msg) -> None:
        if self._link_up(v):
            self._transmit(v, msg.pack(self.mavs[v.index]))

    def _link_up(self, v: Vehicle) -> bool:
        """Whether a message from ``v`` gets onto the wire now (test-side impairments)."""
        if v.remote is None or v.link_lost:
            return False
        imp = v.impairment
        return not (self.dyn.t < imp.outage_until or (imp.loss and self.rng.random() < imp.loss))

    def _transmit(self, v: Vehicle, data: bytes) -> None:
        imp = v.impairment
        if imp.latency_s > 0:
            due = time.monotonic() + imp.latency_s
            v.delayed.append((due, data))
            self._delayed_due = min(self._delayed_due, due)
        else:
            self._sendto(v, data)

    @staticmethod
    def _sendto(v: Vehicle, data: bytes) -> None:
        try:
            v.sock.sendto(data, v.remote)
        except OSError:  # nobody listening (yet): PX4 keeps sending too
            pass

    def _flush_delayed(self) -> None:
        wall = time.monotonic()
        if wall < self._delayed_due:
            return
        self._delayed_due = float("inf")
        for v in self.vehicles:
            if v.delayed and v.remote:
                ready = [d for d in v.delayed if d[0] <= wall]
                v.delayed = [d for d in v.delayed if d[0] > wall]
                for _, data in ready:
                    self._sendto(v, data)
            if v.delayed:
                self._delayed_due = min(self._delayed_due, *(d[0] for d in v.delayed))

    def _receive(self, timeout: float) -> None:
        for key, _ in self.sel.select(timeout):
            v: Vehicle = key.data
            while True:
                try:
                    data, addr = v.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                v.datagrams_in += 1
                imp = v.impairment
                if v.link_lost or self.dyn.t < imp.outage_until or (imp.loss and self.rng.random() < imp.loss):
                    continue
                v.remote = addr
                if self._ping(v, data):
                    continue
                try:
                    msgs = self.parsers[v.index].parse_buffer(data) or []
                except Exception:  # malformed MAVLink is dropped, as PX4 does
                    self.bad_packets += 1
                    continue
                for m in msgs:
                    if m.get_type() == "BAD_DATA":
                        self.bad_packets += 1
                        continue
                    with self.lock:
                        self._handle(v, m)

    def _ping(self, v: Vehicle, data: bytes) -> bool:
        """Handle a datagram that is one unsigned MAVLink 2 PING straight from its bytes; False for
        anything else. MAVSDK sends every system's PING on every link of its instance: 2,500 at
        once every 5 s for 50 drones. One PX4 per drone answers its 50 at ease; through pymavlink,
        50 simulated ones in one process stalled half a second on them, telemetry and all."""
        n = len(data)
        if (
            n < 12
            or data[0] != 0xFD
            or data[7] != PING_ID
            or data[8]
            or data[9]
            or data[2]
            or n != 12 + data[1]
            or data[1] > 14
        ):
            return False
        crc = mav.x25crc(data[1 : n - 2])
        crc.accumulate(PING_CRC_EXTRA)
        if crc.crc != data[n - 2] | data[n - 1] << 8:
            self.bad_packets += 1
            return True
        time_usec, seq, target, _ = struct.unpack("<QIBB", data[10 : n - 2] + bytes(14 - data[1]))
        if target != 0 or not self._link_up(v):  # PX4 answers broadcast pings only
            return True
        with self.lock:
            out = self.mavs[v.index]
            payload = struct.pack("<QIBB", time_usec, seq, data[5], data[6]).rstrip(b"\0") or b"\0"
            frame = bytes((0xFD, len(payload), 0, 0, out.seq, v.sysid, 1, PING_ID, 0, 0)) + payload
            out.seq = (out.seq + 1) % 256
        crc = mav.x25crc(frame[1:])
        crc.accumulate(PING_CRC_EXTRA)
        self._transmit(v, frame + struct.pack("<H", crc.crc))
        return True

    def statustext(self, v: Vehicle, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        v.texts.append((self.dyn.t, severity, text))
        self._send(v, mav.MAVLink_statustext_message(severity, text.encode()[:50]))

    # --- messages from the GCS ---------------------------------------------------------------

    def _handle(self, v: Vehicle, m) -> None:
        kind = m.get_type()
        gcs = (m.get_srcSystem(), m.get_srcComponent())  # replies of the mission protocol go to the sender
        target = getattr(m, "target_system", None)
        if target not in (None, 0, v.sysid):
            return  # not for us
        if kind == "COMMAND_LONG":
            if m.target_component not in (0, 1):
                return
            self._command(v, m)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(v, m)
        elif kind == "LED_CONTROL":
            if m.pattern == 255 and m.custom_len >= 3:
                v.led_control = tuple(int(b) for b in m.custom_bytes[:3])
                self._light(v)
                self._send(v, self._led_msg(v))
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            names = list(PARAMS)
            if m.param_index >= 0 and m.param_index < len(names):
                name = names[m.param_index]
            if name in PARAMS:
                self._param_value(v, name)
        elif kind == "PARAM_REQUEST_LIST":
            for name in PARAMS:
                self._param_value(v, name)
        elif kind == "PARAM_SET":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            if name in PARAMS:
                v.params[name] = float(_unpack_param(m.param_value, PARAMS[name][1]))
                self._param_value(v, name)
                self._light(v)  # COM_PREARM_MODE; changed output functions wait for take_functions
        elif kind == "MISSION_COUNT" and m.mission_type == mav.MAV_MISSION_TYPE_FENCE:
            v.fence_upload = [None] * m.count
            if m.count > v.fence_capacity:  # PX4 answers a fence it cannot store with NO_SPACE
                v.fence_upload = None
                self._send(
                    v, mav.MAVLink_mission_ack_message(*gcs, mav.MAV_MISSION_NO_SPACE, mav.MAV_MISSION_TYPE_FENCE)
                )
            elif m.count == 0:
                v.fence = []
                self._send(
                    v, mav.MAVLink_mission_ack_message(*gcs, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_FENCE)
                )
            else:
                self._send(v, mav.MAVLink_mission_request_int_message(*gcs, 0, mav.MAV_MISSION_TYPE_FENCE))
        elif kind == "MISSION_ITEM_INT" and m.mission_type == mav.MAV_MISSION_TYPE_FENCE and v.fence_upload is not None:
            if m.seq < len(v.fence_upload):
                v.fence_upload[m.seq] = (m.command, m.param1, m.x / 1e7, m.y / 1e7)
            if m.seq + 1 < len(v.fence_upload):
                self._send(v, mav.MAVLink_mission_request_int_message(*gcs, m.seq + 1, mav.MAV_MISSION_TYPE_FENCE))
            else:
                v.fence, v.fence_upload, v.fence_breached_at_s = [i for i in v.fence_upload if i], None, None
                self._send(
                    v, mav.MAVLink_mission_ack_message(*gcs, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_FENCE)
                )
        elif kind == "MISSION_CLEAR_ALL" and m.mission_type in (mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_ALL):
            v.fence = []
            self._send(v, mav.MAVLink_mission_ack_message(*gcs, mav.MAV_MISSION_ACCEPTED, m.mission_type))
        elif kind == "MISSION_REQUEST_LIST":
            self._send(v, mav.MAVLink_mission_count_message(*gcs, 0, m.mission_type))
        elif kind == "PING" and m.target_system == 0:
            self._send(v, mav.MAVLink_ping_message(m.time_usec, m.seq, *gcs))

    def _ack(self, v: Vehicle, command: int, result: int) -> None:
        self._send(v, mav.MAVLink_command_ack_message(command, result))

    def _command(self, v: Vehicle, m) -> None:
        c, i, d = m.command, v.index, self.dyn
        p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1:
                problem = self._prearm_problem(v)
                if problem and p[1] != 21196:
                    self.statustext(v, f"Preflight Fail: {problem}", mav.MAV_SEVERITY_CRITICAL)
                    return self._ack(v, c, DENIED)
                d.armed[i], v.landed_since, v.armed_at = True, None, self.dyn.t
                v.battery_level, v.failsafe_due = self._battery_warning(v), None  # (only worse levels act)
                v.hold_ned = self.estimate(i)
                v.home_ned = self.estimate(i)
                self.statustext(v, "Armed by external command")
            else:
                if not d.on_ground[i] and p[1] != 21196:
                    return self._ack(v, c, DENIED)
                d.armed[i] = False
                self.statustext(v, "Disarmed by external command")
            return self._ack(v, c, ACCEPTED)
        if c == mav.MAV_CMD_NAV_TAKEOFF:
            if not d.armed[i]:
                return self._ack(v, c, DENIED)
            v.main, v.sub = AUTO, TAKEOFF
            alt = v.params["MIS_TAKEOFF_ALT"] if math.isnan(p[6]) else p[6] - self.origin[2]
            v.hold_ned = self.estimate(i) - [0.0, 0.0, alt]
            self.statustext(v, f"Using default takeoff altitude: {alt:.1f} m")
            return self._ack(v, c, ACCEPTED)
        if c == mav.MAV_CMD_NAV_LAND:
            v.failsafe_due = None  # a mode asked for is the user taking over from a failsafe
            self._set_mode(v, AUTO, LAND)
            return self._ack(v, c, ACCEPTED)
        if c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            v.failsafe_due = None
            self._set_mode(v, AUTO, RTL)
            return self._ack(v, c, ACCEPTED)
        if c == mav.MAV_CMD_DO_SET_MODE:
            main, sub = int(p[1]), int(p[2])
            if main == OFFBOARD and not self._has_setpoints(v):
                return self._ack(v, c, DENIED)
            if main not in (AUTO, OFFBOARD, POSCTL, ALTCTL):
                return self._ack(v, c, UNSUPPORTED)
            self._set_mode(v, main, sub if main == AUTO else 0)
            v.user_mode, v.failsafe_due = (v.main, v.sub), None
            return self._ack(v, c, ACCEPTED)
        if c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = next((k for k, mid in MSG_IDS.items() if mid == int(p[0])), None)
            if name is None:
                return self._ack(v, c, UNSUPPORTED)
            us = p[1]
            v.interval[name] = STREAMS[name] if us == 0 else (0.0 if us < 0 else 1e6 / us)
            self._next_due = 0.0
            return self._ack(v, c, ACCEPTED)
        if c == mav.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p[0])
            if msg_id == 148:
                self._ack(v, c, ACCEPTED)
                return self._send(v, self._autopilot_version(v))
            name = next((k for k, mid in MSG_IDS.items() if mid == msg_id), None)
            if name is None:
                return self._ack(v, c, UNSUPPORTED)
            self._ack(v, c, ACCEPTED)
            return self._send(v, self._stream_message(v, name))
        if c == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(v, c, ACCEPTED)
            return self._send(v, self._autopilot_version(v))
        if c == mav.MAV_CMD_DO_SET_ACTUATOR:
            if round(p[6]) == 0:  # sets 1-6; PX4 has no more
                v.actuator_set = [x if math.isfinite(x) else old for x, old in zip(p[:6], v.actuator_set)]
                v.lights_armed = bool(d.armed[i])
                self._light(v)
            return self._ack(v, c, ACCEPTED)
        if c == mav.MAV_CMD_INJECT_FAILURE:
            if int(v.params["SYS_FAILURE_EN"]) != 1:
                self.statustext(v, "Failure injection disabled (SYS_FAILURE_EN)", mav.MAV_SEVERITY_WARNING)
                return self._ack(v, c, DENIED)
            unit, kind = int(p[0]), int(p[1])
            self._ack(v, c, self._inject(v, unit, kind, int(p[2])))
            if unit == mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
                v.link_lost = kind != mav.FAILURE_TYPE_OK  # after the ACK, as PX4 answers before going silent
            return None
        return self._ack(v, c, UNSUPPORTED)

    def _inject(self, v: Vehicle, unit: int, kind: int, instance: int) -> int:
        ok = kind == mav.FAILURE_TYPE_OK
        if unit == mav.FAILURE_UNIT_SYSTEM_MOTOR:
            motors = range(4) if instance == 0 else [instance - 1]
            for k in motors:
                self.dyn.motor_ok[v.index, k] = ok
        elif unit == mav.FAILURE_UNIT_SENSOR_GPS and kind == mav.FAILURE_TYPE_WRONG:
            v.gps = "3d"  # RTK corrections lost: a plain fix, and the estimate starts to wander
        elif unit == mav.FAILURE_UNIT_SENSOR_GPS:
            v.gps_ok = ok
            v.gps = self.gps if ok else v.gps
        elif unit == mav.FAILURE_UNIT_SYSTEM_BATTERY:
            # "Off" is an empty battery, as PX4's battery simulator forces it; anything else a weak one.
            v.battery_override = None if ok else (0.0 if kind == mav.FAILURE_TYPE_OFF else 0.12)
        elif unit == mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            pass  # applied by the caller once the ACK is out
        else:
            return UNSUPPORTED
        return ACCEPTED

    def take_functions(self, v: Vehicle) -> None:
        """PX4's mixer reads its parameters once a second (``_control`` calls this at each whole
        second of sim time) and takes changed output functions only while disarmed
        (src/lib/mixer_module): on PX4 SITL, lights assigned 0.1 s before arming stayed at the
        disarmed value through the whole show."""
        if self.dyn.armed[v.index]:
            return
        taken = [int(v.params[f"PWM_MAIN_FUNC{n}"]) for n in range(1, OUTPUTS + 1)]
        if taken != v.functions:
            v.functions = taken
            self._light(v)

    def outputs_us(self, v: Vehicle, channels=range(1, OUTPUTS + 1)) -> list[int]:
        """PX4's output values (µs) on these output numbers: an actuator-set function follows its
        set while armed or prearmed (ramping up over OUTPUT_RAMP_S after arming unless prearmed);
        motors follow thrust while armed; anything else, or a set never given, is disarmed."""
        d, i = self.dyn, v.index
        armed, prearmed = bool(d.armed[i]), int(v.params["COM_PREARM_MODE"]) == 2
        ramp = 1.0 if prearmed else min(1.0, (d.t - v.armed_at) / OUTPUT_RAMP_S)
        out = []
        for n in channels:
            f = v.functions[n - 1]
            value = math.nan
            if 301 <= f <= 306 and (armed or prearmed):
                value = v.actuator_set[f - 301]
            elif 101 <= f <= 104 and armed:
                value = 2.0 * float(d.rotor[i, f - 101] / d.af.max_rotor_rad_s) - 1.0
            if not math.isfinite(value):
                out.append(PWM_DISARMED_US)
                continue
            us = PWM_MIN_US + (min(max(value, -1.0), 1.0) + 1.0) / 2.0 * (PWM_MAX_US - PWM_MIN_US)
            out.append(round(PWM_DISARMED_US + (ramp if armed else 1.0) * (us - PWM_DISARMED_US)))
        return out

    def _light(self, v: Vehicle) -> None:
        """The colour the LED driver shows: its outputs' when one carries an actuator set, else
        what LED_CONTROL set."""
        if not any(301 <= v.functions[n - 1] <= 306 for n in LED_OUTPUTS):
            v.led = v.led_control
            return
        span = PWM_MAX_US - PWM_MIN_US
        v.led = tuple(
            round(255 * min(max((us - PWM_MIN_US) / span, 0.0), 1.0)) for us in self.outputs_us(v, LED_OUTPUTS)
        )

    def _has_setpoints(self, v: Vehicle) -> bool:
        """Offboard can be entered (or armed in) only on a recent setpoint."""
        return self.dyn.t - v.last_setpoint <= 0.5

    def _prearm_problem(self, v: Vehicle) -> str | None:
        if v.main == OFFBOARD and not self._has_setpoints(v):
            return "navigation mode Offboard not ready (no setpoints)"
        if not v.gps_ok:
            return "GPS fix lost"
        if self._battery(v) < v.params["BAT_CRIT_THR"]:
            return "battery critically low"
        return None

    def _battery(self, v: Vehicle) -> float:
        return v.battery_override if v.battery_override is not None else float(self.dyn.battery[v.index])

    def _set_mode(self, v: Vehicle, main: int, sub: int) -> None:
        i = v.index
        if (main, sub) == (v.main, v.sub):
            return
        v.main, v.sub = main, sub
        v.rtl_phase = 0
        if main == OFFBOARD:
            v.offboard_since, v.failsafe = self.dyn.t, False
        if main == AUTO and sub in (LOITER, LAND, RTL):
            v.hold_ned = self.estimate(i)

    def _setpoint(self, v: Vehicle, m) -> None:
        mask = m.type_mask
        vals = np.array([m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw], dtype=float)
        if not np.isfinite(vals[[k for k in range(10) if not mask & (1 << (k if k < 9 else 10))]]).all():
            return  # PX4 ignores setpoints with NaN in the fields it is told to use
        v.last_setpoint = self.dyn.t
        v.setpoints += 1
        v.setpoints_span_s = (v.setpoints_span_s[0] if v.setpoints > 1 else self.dyn.t, self.dyn.t)
        pos = vals[:3] + self.local_origin[v.index] if not mask & 0b111 else np.full(3, np.nan)
        vel = vals[3:6] if not mask & 0b111000 else np.zeros(3)
        acc = vals[6:9] if not mask & 0b111000000 else np.zeros(3)
        v.offboard_sp = (pos, vel, acc, vals[9] if not mask & (1 << 10) else self.dyn.euler_of(v.index)[2])

    # --- control and failsafes ---------------------------------------------------------------

    def _takeoff_handling(self, v: Vehicle, dt: float) -> None:
        """PX4's takeoff state machine and the velocity limits it sets: no thrust until spooled up
        (COM_SPOOLUP_TIME) and asked to climb, then the upward limit ramps over MPC_TKO_RAMP_T
        from -g / MPC_Z_VEL_P_ACC (pushing down) to MPC_Z_VEL_MAX_UP; the acceleration
        feed-forward is dropped meanwhile. Offboard motion is bounded only by MPC_XY_VEL_MAX,
        MPC_Z_VEL_MAX_UP and MPC_Z_VEL_MAX_DN (MPC_ACC_* and MPC_JERK_MAX shape PX4's own modes)."""
        d, i, p, now = self.dyn, v.index, v.params, self.dyn.t
        armed = bool(d.armed[i])
        on_ground = bool(d.on_ground[i])
        v.ground_since = (v.ground_since if v.ground_since is not None else now) if on_ground else None
        want = armed and (
            (not np.isnan(d.sp_pos[i, 2]) and d.sp_pos[i, 2] < d.pos[i, 2] - 1e-3)
            or d.sp_vel[i, 2] < 0
            or d.sp_acc[i, 2] < 0
        )
        # PX4's land detector clears "landed" as soon as the thrust rises (it needs low thrust to
        # hold it): in flight and asked to climb, a drone on the ground is taking off.
        landed = on_ground and now - v.ground_since >= LANDED_AFTER_S and not (v.takeoff == FLIGHT and want)
        if not armed:
            v.takeoff = DISARMED
        if v.takeoff == DISARMED and armed:
            v.takeoff = SPOOLUP
        if v.takeoff == SPOOLUP and now - v.armed_at >= p["COM_SPOOLUP_TIME"]:
            v.takeoff = READY_FOR_TAKEOFF
        if v.takeoff == READY_FOR_TAKEOFF and want:
            v.takeoff, v.ramp_progress = RAMPUP, 0.0
        if v.takeoff == RAMPUP:
            ramp_t = p["MPC_TKO_RAMP_T"]
            v.ramp_progress = v.ramp_progress + dt / ramp_t if ramp_t > dt else 1.0
            if v.ramp_progress >= 1.0:
                v.takeoff = FLIGHT
        elif v.takeoff == FLIGHT and landed:
            v.takeoff = READY_FOR_TAKEOFF
        up_max = p["MPC_Z_VEL_MAX_UP"]
        start = -G / max(p["MPC_Z_VEL_P_ACC"], 0.01)
        if v.takeoff < RAMPUP:
            up = start
        elif v.takeoff == RAMPUP:  # progress < 1 here: at 1 it became FLIGHT
            up = start + v.ramp_progress * (up_max - start)
            if not np.isnan(d.sp_vel[i, 2]):
                d.sp_acc[i, 2] = np.nan
        else:
            up = up_max
        d.vel_limit[i] = (p["MPC_XY_VEL_MAX"], up, max(p["MPC_Z_VEL_MAX_DN"], 0.0))
        d.thrust_on[i] = v.takeoff >= RAMPUP

    def _wander(self, dt: float) -> None:
        """Each estimate's error, one step of a first-order Gauss-Markov process of its GPS's size."""
        fixes = tuple(v.gps for v in self.vehicles)
        if self._wander_of != (fixes, dt):  # only when a fix changes
            q = [GPS_QUALITY[f] for f in fixes]
            a = np.exp(-dt / np.array([g.wander_tau_s for g in q]))[:, None]
            sigma = np.array([[g.wander_h_m, g.wander_h_m, g.wander_v_m] for g in q])
            b = np.exp(-dt / HEADING_TAU_S)
            heading = np.radians([g.heading_wander_deg for g in q]) * np.sqrt(1.0 - b * b)
            self._wander_of, self._wander_step = (fixes, dt), (a, sigma * np.sqrt(1.0 - a * a), b, heading)
        a, step, b, heading = self._wander_step
        noise = self._wander_rng.standard_normal((self.n, 4))
        wander = self.estimate_error - self.estimate_bias
        self.estimate_error[:] = self.estimate_bias + a * wander + step * noise[:, :3]
        self.dyn.heading_error[:] = b * self.dyn.heading_error + heading * noise[:, 3]

    def estimate(self, i: int) -> np.ndarray:
        """Where vehicle i's PX4 believes it is (NED m from the simulator's origin)."""
        return self.dyn.pos[i] + self.estimate_error[i]

    def _control(self) -> None:
        d, now = self.dyn, self.dyn.t
        control_dt = 1.0 / CONTROL_HZ
        self._wander(control_dt)
        est = d.pos + self.estimate_error
        if int(now) != self._params_read_s:
            self._params_read_s = int(now)
            for v in self.vehicles:
                self.take_functions(v)
        for v in self.vehicles:
            i = v.index
            d.sp_vel[i] = 0.0
            d.sp_acc[i] = 0.0
            if v.main == OFFBOARD and d.armed[i]:
                if now - v.last_setpoint > v.params["COM_OF_LOSS_T"] and not v.failsafe:
                    v.failsafe = True
                    self.statustext(v, "Failsafe activated", mav.MAV_SEVERITY_CRITICAL)
                    act = int(v.params["COM_OBL_RC_ACT"])
                    self._set_mode(v, AUTO, LAND if act == 4 else LOITER if act == 5 else RTL)
                    if v.sub == RTL:
                        self.statustext(v, "RTL: start return", mav.MAV_SEVERITY_INFO)
                else:
                    pos, vel, acc, yaw = v.offboard_sp or (est[i].copy(), np.zeros(3), np.zeros(3), 0.0)
                    if v.flyaway_mps is not None:
                        pos, vel = pos + v.flyaway_mps * (now - v.flyaway_t0), vel + v.flyaway_mps
                    d.sp_pos[i], d.sp_vel[i], d.sp_acc[i], d.sp_yaw[i] = pos, vel, acc, yaw
            elif v.main == AUTO and v.sub in (TAKEOFF, LOITER):
                d.sp_pos[i] = v.hold_ned
                if v.sub == TAKEOFF and abs(est[i, 2] - v.hold_ned[2]) < 0.3:
                    v.sub = LOITER
            elif v.main == AUTO and v.sub == RTL:
                home = v.home_ned
                if v.rtl_phase == 0:
                    d.sp_pos[i] = [
                        v.hold_ned[0],
                        v.hold_ned[1],
                        min(v.hold_ned[2], home[2]) - v.params["RTL_RETURN_ALT"],
                    ]
                    if abs(est[i, 2] - d.sp_pos[i, 2]) < 0.5:
                        v.rtl_phase = 1
                        v.hold_ned = d.sp_pos[i].copy()
                elif v.rtl_phase == 1:
                    step = home[:2] - est[i, :2]
                    dist = np.linalg.norm(step)
                    d.sp_pos[i] = [est[i, 0], est[i, 1], v.hold_ned[2]]
                    d.sp_vel[i, :2] = step / max(dist, 1e-9) * min(2.8, dist)
                    d.sp_pos[i, :2] = np.nan
                    if dist < 0.5:
                        self.statustext(v, "RTL: land at destination")
                        self._set_mode(v, AUTO, LAND)
            if v.main == AUTO and v.sub == LAND:
                d.sp_pos[i] = [v.hold_ned[0], v.hold_ned[1], np.nan]
                d.sp_vel[i, 2] = v.params["MPC_LAND_SPEED"]
            if not d.armed[i]:
                d.sp_pos[i] = np.nan
                d.vel_int[i] = 0.0
            # Landing detection and disarm after COM_DISARM_LAND.
            if d.armed[i] and d.on_ground[i] and (v.main, v.sub) == (AUTO, LAND):
                if v.landed_since is None:
                    v.landed_since = now
                    self.statustext(v, "Landing detected")
                elif now - v.landed_since > v.params["COM_DISARM_LAND"]:
                    d.armed[i] = False
                    self.statustext(v, "Disarmed by landing")
                    self._set_mode(v, *v.user_mode)  # PX4 returns to the user's mode, e.g. OFFBOARD
            d.sp_pos[i] -= self.estimate_error[i]  # PX4 flies its estimate to the setpoint (NaN stays NaN)
            self._takeoff_handling(v, control_dt)
            self._fence(v)
            if d.armed[i]:
                self._battery_failsafe(v)

    def _battery_warning(self, v: Vehicle) -> int:
        """The battery's warning level now: 0 none, 1 low, 2 critical, 3 emergency."""
        batt, p = self._battery(v), v.params
        return (
            3 if batt < p["BAT_EMERGEN_THR"] else 2 if batt < p["BAT_CRIT_THR"] else 1 if batt < p["BAT_LOW_THR"] else 0
        )

    def _battery_failsafe(self, v: Vehicle) -> None:
        """PX4's battery failsafe (commander's failsafe framework): each warning level worse than
        the last acts once, as COM_LOW_BAT_ACT says (0 warn; 2 land at critical; 3 return at
        critical, land at emergency), after COM_FAIL_ACT_T in Hold. A mode asked for meanwhile
        (or later) is the user taking over: the waiting action is dropped (``_command``)."""
        level = self._battery_warning(v)
        if level > v.battery_level:
            v.battery_level = level
            act = int(v.params["COM_LOW_BAT_ACT"])
            mode = {(2, 2): LAND, (2, 3): LAND, (3, 2): RTL, (3, 3): LAND}.get((act, level))
            name = BATTERY_LEVELS[level]
            if mode is None:
                self.statustext(
                    v, f"{name} battery level", mav.MAV_SEVERITY_WARNING if level == 1 else mav.MAV_SEVERITY_CRITICAL
                )
            else:
                delay = float(v.params["COM_FAIL_ACT_T"])
                self.statustext(
                    v,
                    f"{name} battery: failsafe, Hold for {delay:.0f} s",  # (a STATUSTEXT holds 50)
                    mav.MAV_SEVERITY_CRITICAL,
                )
                v.failsafe_due = (self.dyn.t + delay, (AUTO, mode))
                self._set_mode(v, AUTO, LOITER)
        if v.failsafe_due is not None and self.dyn.t >= v.failsafe_due[0]:
            (_, mode), v.failsafe_due = v.failsafe_due, None
            self.statustext(
                v, "Failsafe: " + ("landing" if mode[1] == LAND else "returning"), mav.MAV_SEVERITY_CRITICAL
            )
            self._set_mode(v, *mode)

    def _fence(self, v: Vehicle) -> None:
        """PX4's geofence: the uploaded polygons and circles, and GF_MAX_VER_DIST above home."""
        if v.fence_breached or not self.dyn.armed[v.index]:
            return
        ceiling = float(v.params["GF_MAX_VER_DIST"])
        if ceiling > 0 and v.home_ned[2] - self.estimate(v.index)[2] > ceiling:
            self._breach(v)
            return
        if not v.fence:
            return
        lat, lon = self._latlon(self.estimate(v.index))
        inclusions, inside_any, excluded, polygon = 0, False, False, []
        for cmd, p1, flat, flon in v.fence:
            if cmd == mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION:
                dn = math.radians(lat - flat) * EARTH_RADIUS_M
                de = math.radians(lon - flon) * EARTH_RADIUS_M * math.cos(math.radians(flat))
                inclusions += 1
                inside_any |= math.hypot(dn, de) <= p1
            elif cmd in (
                mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            ):
                polygon.append((flat, flon))  # a polygon's vertices come in a row; param1 is their count
                if len(polygon) == int(p1):
                    inside = _inside(lat, lon, polygon)
                    if cmd == mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION:
                        inclusions, inside_any = inclusions + 1, inside_any or inside
                    else:
                        excluded |= inside
                    polygon = []
        if (inclusions and not inside_any) or excluded:
            self._breach(v)

    def _breach(self, v: Vehicle) -> None:
        v.fence_breached_at_s = self.now()
        self.statustext(v, "Geofence violated", mav.MAV_SEVERITY_CRITICAL)
        action = int(v.params["GF_ACTION"])
        if action == 2:
            self._set_mode(v, AUTO, LOITER)
        elif action == 3:
            self._set_mode(v, AUTO, RTL)
        elif action == 5:
            self._set_mode(v, AUTO, LAND)
        elif action == 4:
            self.dyn.armed[v.index] = False

    def _log(self) -> None:
        d = self.dyn
        commanded = np.nan_to_num(d.sp_pos + self.estimate_error)  # as asked, before PX4 flies its estimate
        pos, vel, sp, armed = d.pos.tolist(), d.vel.tolist(), commanded.tolist(), d.armed.tolist()
        for v in self.vehicles:
            i = v.index
            if v.lights_armed is not None and (
                armed[i] != v.lights_armed or armed[i] and d.t - v.armed_at < OUTPUT_RAMP_S + 0.05
            ):
                self._light(v)  # arming (and its ramp) and disarming move the outputs
                v.lights_armed = armed[i]
            if self.flight_log:
                v.log.append(LogRow(d.t, tuple(pos[i]), tuple(vel[i]), tuple(sp[i]), v.mode_name, armed[i], v.led))

    # --- telemetry ---------------------------------------------------------------------------

    def _latlon(self, ned_m: np.ndarray) -> tuple[float, float]:
        lat0, lon0, _ = self.origin
        n, e, _ = ned_m
        return (
            lat0 + math.degrees(n / EARTH_RADIUS_M),
            lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0)))),
        )

    def _streams(self) -> None:
        now = self.dyn.t
        if now < self._next_due:
            return  # nothing due anywhere: skip the walk over every vehicle's streams
        soonest = np.inf
        for v in self.vehicles:
            for name, hz in v.interval.items():
                if hz <= 0:
                    continue
                due = v.next_send.get(name, 0.0)
                if now >= due:
                    # Streams run on simulated time, which moves on at control steps: one faster
                    # than the control loop (ATTITUDE at 100 Hz) sends what fell due since the last
                    # step; one far behind (just turned on) starts again from now.
                    n = min(int((now - due) * hz + 1e-9) + 1, math.ceil(hz / CONTROL_HZ))
                    due = v.next_send[name] = max(due + n / hz, now)
                    message = self._stream_message(v, name)
                    for _ in range(n):
                        self._send(v, message)
                soonest = min(soonest, due)
        self._next_due = soonest

    def _led_msg(self, v: Vehicle):
        r, g, b = v.led
        return mav.MAVLink_named_value_int_message(
            int(self.dyn.t * 1000) & 0xFFFFFFFF, b"LED_RGB", (r << 16) | (g << 8) | b
        )

    def _autopilot_version(self, v: Vehicle):
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        )
        return mav.MAVLink_autopilot_version_message(
            caps, (1 << 24) | (18 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0010, 1000 + v.sysid
        )

    def _stream_message(self, v: Vehicle, name: str):
        d, i = self.dyn, v.index
        ms = int(d.t * 1000) & 0xFFFFFFFF
        pos = self.estimate(i) if name in POSITION_STREAMS else None
        if name == "HEARTBEAT":
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if d.armed[i] else 0)
            status = (
                mav.MAV_STATE_CRITICAL
                if v.failsafe and d.armed[i]
                else (mav.MAV_STATE_ACTIVE if d.armed[i] else mav.MAV_STATE_STANDBY)
            )
            return mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, (v.main << 16) | (v.sub << 24), status, 3
            )
        if name == "SYS_STATUS":
            health = SENSORS & ~(0 if v.gps_ok else mav.MAV_SYS_STATUS_SENSOR_GPS)
            if self._prearm_problem(v) is None and not d.armed[i]:
                health |= PREARM
            batt = self._battery(v)
            return mav.MAVLink_sys_status_message(
                SENSORS | PREARM,
                SENSORS | PREARM,
                health,
                200,
                int((14.0 + 2.8 * batt) * 1000),
                800,
                int(batt * 100),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        if name == "EXTENDED_SYS_STATE":
            if not d.armed[i] or d.on_ground[i]:
                landed = mav.MAV_LANDED_STATE_ON_GROUND
            elif v.main == AUTO and v.sub == TAKEOFF:
                landed = mav.MAV_LANDED_STATE_TAKEOFF
            elif v.main == AUTO and v.sub == LAND:
                landed = mav.MAV_LANDED_STATE_LANDING
            else:
                landed = mav.MAV_LANDED_STATE_IN_AIR
            return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)
        if name == "LOCAL_POSITION_NED":
            p, vel = pos - self.local_origin[i], d.vel[i]
            return mav.MAVLink_local_position_ned_message(ms, *map(float, p), *map(float, vel))
        if name == "GLOBAL_POSITION_INT":
            lat, lon = self._latlon(pos)
            alt = self.origin[2] - pos[2]
            return mav.MAVLink_global_position_int_message(
                ms,
                int(lat * 1e7),
                int(lon * 1e7),
                int(alt * 1000),
                int(-pos[2] * 1000),
                *(int(x * 100) for x in d.vel[i]),
                int((math.degrees(d.euler_of(i)[2]) % 360) * 100),
            )
        if name == "ATTITUDE":
            r, p, y = d.euler_of(i)
            w = d.omega[i]
            return mav.MAVLink_attitude_message(ms, float(r), float(p), float(y), *map(float, w))
        if name == "GPS_RAW_INT":
            lat, lon = self._latlon(pos)
            q = GPS_QUALITY[v.gps]
            return mav.MAVLink_gps_raw_int_message(
                int(d.t * 1e6),
                q.fix_type if v.gps_ok else mav.GPS_FIX_TYPE_NO_FIX,
                int(lat * 1e7),
                int(lon * 1e7),
                int((self.origin[2] - pos[2]) * 1000),
                80,
                120,
                int(np.linalg.norm(d.vel[i, :2]) * 100),
                0,
                14 if v.gps_ok else 0,
                h_acc=round(q.h_acc_m * 1000),
                v_acc=round(q.v_acc_m * 1000),
            )
        if name == "BATTERY_STATUS":
            batt = self._battery(v)
            return mav.MAVLink_battery_status_message(
                0,
                mav.MAV_BATTERY_FUNCTION_ALL,
                mav.MAV_BATTERY_TYPE_LIPO,
                2500,
                [int((3.5 + 0.7 * batt) * 1000)] * 4 + [65535] * 6,
                800,
                -1,
                -1,
                int(batt * 100),
            )
        if name == "HOME_POSITION":
            lat0, lon0, alt0 = self.origin
            h = v.home_ned
            hlat = lat0 + math.degrees(h[0] / EARTH_RADIUS_M)
            hlon = lon0 + math.degrees(h[1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
            return mav.MAVLink_home_position_message(
                int(hlat * 1e7), int(hlon * 1e7), int((alt0 - h[2]) * 1000), 0.0, 0.0, 0.0, [1, 0, 0, 0], 0, 0, 0
            )
        if name == "ALTITUDE":
            amsl = self.origin[2] - pos[2]
            return mav.MAVLink_altitude_message(
                int(d.t * 1e6),
                float(amsl),
                float(amsl),
                float(-pos[2]),
                float(-pos[2]),
                float(-pos[2]),
                float("nan"),
            )
        if name == "VFR_HUD":
            return mav.MAVLink_vfr_hud_message(
                float(np.linalg.norm(d.vel[i, :2])),
                float(np.linalg.norm(d.vel[i, :2])),
                int(math.degrees(d.euler_of(i)[2]) % 360),
                50 if d.armed[i] else 0,
                float(self.origin[2] - pos[2]),
                float(-d.vel[i, 2]),
            )
        if name == "NAMED_VALUE_INT":
            return self._led_msg(v)
        if name == "ACTUATOR_OUTPUT_STATUS":
            return mav.MAVLink_actuator_output_status_message(
                int(d.t * 1e6), OUTPUTS, [float(x) for x in self.outputs_us(v)] + [0.0] * (32 - OUTPUTS)
            )
        raise KeyError(name)

    def _param_value(self, v: Vehicle, name: str) -> None:
        integer = PARAMS[name][1]
        kind = mav.MAV_PARAM_TYPE_INT32 if integer else mav.MAV_PARAM_TYPE_REAL32
        self._send(
            v,
            mav.MAVLink_param_value_message(
                name.encode(), _pack_param(v.params[name], integer), kind, len(PARAMS), list(PARAMS).index(name)
            ),
        )


def _inside(lat: float, lon: float, verts: list[tuple[float, float]]) -> bool:
    inside = False
    for (a_lat, a_lon), (b_lat, b_lon) in zip(verts, verts[1:] + verts[:1]):
        if (a_lon > lon) != (b_lon > lon):
            cross = a_lat + (lon - a_lon) * (b_lat - a_lat) / (b_lon - a_lon)
            if lat < cross:
                inside = not inside
    return inside
