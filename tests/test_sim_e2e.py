"""The simulator through real MAVSDK 4 over real UDP: what a PX4 drone must do for our GCS.

Each test starts its own fleet on ports the OS chose (the vehicles bind port 0 and write to a GCS
port checked free, where MAVSDK listens with udpin://), so nothing else on loopback can interfere.
"""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from fleet.ports import free_port_block
from fleet.session import native_plugin
from fleet.sim.px4 import AUTO, LAND, LOITER, OFFBOARD, RTL, SimFleet

pytestmark = pytest.mark.timeout(120)


class Drone:
    def __init__(self, system):
        self.system = system
        self.action, self.tel, self.off = ActionAsync(system), TelemetryAsync(system), OffboardAsync(system)
        self.param, self.direct, self.failure = ParamAsync(system), MavlinkDirectAsync(system), FailureAsync(system)

    async def wait_armable(self, timeout=15.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            h = await self.tel.health()
            if h.is_armable and h.is_global_position_ok and h.is_home_position_ok:
                return h
            await asyncio.sleep(0.2)
        raise AssertionError(f"never armable: {h}")

    async def up(self, altitude=5.0):
        await self.wait_armable()
        await self.action.set_takeoff_altitude(altitude)
        await self.action.arm()
        await self.action.takeoff()
        await until(lambda: self.down_m() < -altitude + 0.3, 20, self)

    def down_m(self):
        return self._pos.position.down_m

    async def refresh(self):
        self._pos = await self.tel.position_velocity_ned()
        return self._pos


async def until(predicate, timeout, drone=None):
    """Wait for ``predicate()`` (a bool or an awaitable bool), refreshing ``drone``'s position first."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if drone is not None:
            await drone.refresh()
        result = predicate()
        if asyncio.iscoroutine(result):
            result = await result
        if result:
            return
        await asyncio.sleep(0.1)
    raise AssertionError("condition not met in time")


async def connect(fleet: SimFleet, sysid: int = 1):
    port = fleet.vehicles[sysid - 1].remote[1]
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = await m.first_autopilot(timeout_s=10)
    return m, Drone(system)


def fly(coro_fn, drones=1, speed=1.0):
    async def main():
        base = free_port_block(drones)
        fleet = SimFleet(drones, remote_ports=[base + i for i in range(drones)], speed=speed, stream_scale=0.5).start()
        m = None
        try:
            m, drone = await connect(fleet)
            await coro_fn(fleet, drone)
        finally:
            if m is not None:
                done = m.destroy()
                if asyncio.iscoroutine(done):
                    await done
            fleet.stop()

    asyncio.run(main())


@pytest.mark.slow
def test_discover_arm_takeoff_params_land_disarm():
    async def scenario(fleet, d):
        assert await d.system.get_system_id() == 1
        assert await d.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        assert await d.param.get_param_int("COM_OBL_RC_ACT") == 0
        await d.param.set_param_int("COM_OBL_RC_ACT", 5)
        assert await d.param.get_param_int("COM_OBL_RC_ACT") == 5
        await d.wait_armable()
        await d.action.set_takeoff_altitude(4.0)
        await d.action.arm()
        await until(d.tel.armed, 3)  # heartbeat shows it within its 1 Hz tick
        await d.action.takeoff()
        await until(lambda: d.down_m() < -3.7, 20, d)
        v = fleet.vehicles[0]
        assert (v.main, v.sub) in ((AUTO, LOITER), (AUTO, 2))
        await d.action.land()
        await until(lambda: not fleet.dyn.armed[0], 30, d)
        assert any("Disarmed by landing" in text for _, _, text in v.texts)

    fly(scenario)


@pytest.mark.slow
def test_offboard_position_velocity_acceleration_and_led():
    async def scenario(fleet, d):
        await d.refresh()
        await d.up(5.0)
        await d.refresh()
        start = d._pos.position
        await d.off.set_position_velocity_acceleration_ned(
            PositionNedYaw(start.north_m, start.east_m, start.down_m, 0.0),
            VelocityNedYaw(0, 0, 0, 0),
            AccelerationNed(0, 0, 0),
        )
        await d.off.start()
        # A minimum-jerk 6 m move north in 6 s, streamed at 25 Hz with velocity and acceleration feed-forward.
        errors = []
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < 8.0:
            s = min(t / 6.0, 1.0)
            p = 6 * (10 * s**3 - 15 * s**4 + 6 * s**5)
            v = 6 * (30 * s**2 - 60 * s**3 + 30 * s**4) / 6.0 if s < 1 else 0.0
            a = 6 * (60 * s - 180 * s**2 + 120 * s**3) / 36.0 if s < 1 else 0.0
            await d.off.set_position_velocity_acceleration_ned(
                PositionNedYaw(start.north_m + p, start.east_m, start.down_m, 0.0),
                VelocityNedYaw(v, 0, 0, 0),
                AccelerationNed(a, 0, 0),
            )
            errors.append(abs(fleet.dyn.pos[0, 0] - (start.north_m + p)))
            await asyncio.sleep(0.04)
        assert fleet.vehicles[0].main == OFFBOARD
        assert fleet.dyn.pos[0, 0] == pytest.approx(start.north_m + 6.0, abs=0.3)
        assert max(errors) < 1.5
        fields = {
            "target_system": 1,
            "target_component": 1,
            "instance": 0,
            "pattern": 255,
            "custom_len": 3,
            "custom_bytes": [255, 0, 128] + [0] * 21,
        }
        await d.direct.send_message(MavlinkMessage("LED_CONTROL", 245, 190, 1, 1, json.dumps(fields)))
        await until(lambda: fleet.vehicles[0].led == (255, 0, 128), 3)
        await until(lambda: fleet.vehicles[0].log[-1].led_rgb == (255, 0, 128), 1)  # and the flight log has it
        await d.off.stop()
        await d.action.land()

    fly(scenario)


def test_actuator_set_outputs_follow_px4s_rules_and_are_reported_when_asked():
    """PX4's mixer: an output with an actuator-set function follows MAV_CMD_DO_SET_ACTUATOR only
    while armed or prearmed (else its disarmed value), linearly from MIN at -1 to MAX at +1; NaN
    leaves a set unchanged; ACTUATOR_OUTPUT_STATUS comes only once asked for. A changed output
    function is taken when PX4 next reads its parameters (once a second), and only while disarmed."""

    async def scenario(fleet, d):
        v = fleet.vehicles[0]
        seen = []
        handle = native_plugin(d.tel).subscribe_actuator_output_status(lambda s, _: seen.append(list(s.actuator)))
        await asyncio.sleep(1.0)
        assert not seen  # PX4 does not stream it on its own
        await d.tel.set_rate_actuator_output_status(20.0)

        async def command(*params):
            fields = {"target_system": 1, "target_component": 1, "command": 187, "confirmation": 0}
            fields |= {f"param{n}": p for n, p in enumerate(params, start=1)}
            await d.direct.send_message(MavlinkMessage("COMMAND_LONG", 245, 190, 1, 1, json.dumps(fields)))

        async def outputs():
            seen.clear()
            await until(lambda: len(seen) >= 2, 3)
            return seen[-1][:8]

        await command(0.5, -1.0, 1.0, None, None, None, 0)
        assert await outputs() == [900] * 8  # no output carries a set yet, motors disarmed
        for n, function in ((5, 301), (6, 302), (7, 303)):
            await d.param.set_param_int(f"PWM_MAIN_FUNC{n}", function)
        assert await outputs() == [900] * 8  # disarmed and not prearmed: the disarmed value
        assert v.led == (0, 0, 0)
        await d.param.set_param_int("COM_PREARM_MODE", 2)
        await until(lambda: seen and seen[-1][4] != 900, 1.5)  # the functions taken within a second
        assert await outputs() == [900] * 4 + [1750, 1000, 2000, 900]
        assert v.led == (191, 0, 255)
        await command(None, 0.0, None, None, None, None, 0)  # green alone; red and blue stay
        assert await outputs() == [900] * 4 + [1750, 1500, 2000, 900]
        await command(-1.0, -1.0, -1.0, None, None, None, 1)  # index 1: sets 7-12, which PX4 has not
        assert await outputs() == [900] * 4 + [1750, 1500, 2000, 900]
        await d.action.arm()
        await d.param.set_param_int("PWM_MAIN_FUNC8", 301)
        await asyncio.sleep(1.5)
        assert (await outputs())[7] == 900  # armed: PX4 keeps the functions it has
        await d.action.disarm()
        await until(lambda: seen and seen[-1][7] != 900, 1.5)
        assert (await outputs())[4:] == [1750, 1500, 2000, 1750]  # disarmed (prearmed): taken
        native_plugin(d.tel).unsubscribe_actuator_output_status(handle)

    fly(scenario)


@pytest.mark.slow
def test_offboard_loss_failsafe_like_px4():
    """Defaults: RTL 1 s after the last setpoint, 'Failsafe activated' at once (recorded PX4 session)."""

    async def scenario(fleet, d):
        await d.refresh()
        await d.up(5.0)
        await d.refresh()
        p = d._pos.position
        sp = PositionNedYaw(p.north_m, p.east_m, p.down_m, 0.0)
        await d.off.set_position_ned(sp)
        await d.off.start()
        for _ in range(25):
            await d.off.set_position_ned(sp)
            await asyncio.sleep(0.04)
        v = fleet.vehicles[0]
        # Cut the GCS -> vehicle direction only: setpoints stop arriving, telemetry still flows.
        v.impairment.loss = 0.0
        fleet_receive = fleet._receive
        fleet._receive = lambda timeout: time.sleep(timeout)
        cut = fleet.now()
        await until(lambda: v.failsafe, 5)
        text_t = next(t for t, _, text in v.texts if text == "Failsafe activated")
        assert 0.9 <= text_t - cut <= 1.3
        assert (v.main, v.sub) == (AUTO, RTL)
        fleet._receive = fleet_receive
        await until(lambda: fleet.dyn.pos[0, 2] < p.down_m - 2.0, 10)  # it climbs first, like PX4's RTL

    fly(scenario)


@pytest.mark.slow
def test_fault_injection_through_mavsdk():
    async def scenario(fleet, d):
        await d.refresh()
        await d.param.set_param_int("SYS_FAILURE_EN", 1)
        d.failure = FailureAsync(d.system)  # MAVSDK's plugin reads SYS_FAILURE_EN when it starts
        await d.up(6.0)
        await d.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        await until(lambda: not fleet.vehicles[0].gps_ok, 3)
        await asyncio.sleep(1.0)
        assert not (await d.tel.health()).is_global_position_ok
        await d.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
        await d.failure.inject(FailureUnit.SYSTEM_BATTERY, FailureType.OFF, 0)
        # PX4's battery failsafe: Hold for COM_FAIL_ACT_T (5 s), then its action (SITL's 3: land when empty).
        await until(lambda: fleet.vehicles[0].sub == LOITER, 3)
        await asyncio.sleep(3.0)
        assert fleet.vehicles[0].sub == LOITER
        await until(lambda: fleet.vehicles[0].sub == LAND, 4)
        await d.failure.inject(FailureUnit.SYSTEM_BATTERY, FailureType.OK, 0)
        # Link lost: the vehicle goes silent, MAVSDK sees it disconnect, and it comes back when restored.
        await d.failure.inject(FailureUnit.SYSTEM_MAVLINK_SIGNAL, FailureType.OFF, 0)
        await until(lambda: fleet.vehicles[0].link_lost, 3)
        await until(lambda: _not(d.system.is_connected()), 8)
        fleet.vehicles[0].link_lost = False  # test side: the radio comes back
        await until(d.system.is_connected, 8)
        z = fleet.dyn.pos[0, 2]
        await d.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 0)
        await until(lambda: fleet.dyn.pos[0, 2] > z + 2.0 or fleet.dyn.on_ground[0], 5)  # the drone falls

    fly(scenario)


@pytest.mark.slow
def test_battery_failsafe_acts_as_com_low_bat_act_says_and_a_mode_asked_in_its_hold_takes_over():
    """PX4's battery failsafe, as its failsafe framework has it: with COM_LOW_BAT_ACT 0 a critical
    battery is only a warning; with Land, an empty one holds COM_FAIL_ACT_T and then lands, unless
    a mode asked for in that hold takes the drone over (how a GCS flies it out of a formation)."""

    async def scenario(fleet, d):
        v = fleet.vehicles[0]
        await d.param.set_param_int("COM_LOW_BAT_ACT", 0)
        await d.up(6.0)
        v.battery_override = 0.06  # under BAT_CRIT_THR (0.07)
        await asyncio.sleep(1.5)
        assert v.failsafe_due is None and v.sub not in (LAND, RTL)
        assert any("Critical battery" in text for _, _, text in v.texts)
        await d.param.set_param_int("COM_LOW_BAT_ACT", 2)
        v.battery_override = 0.0  # empty: the emergency level, worse than the critical one it warned of
        await until(lambda: v.failsafe_due is not None, 2)
        assert v.failsafe_due[1] == (AUTO, LAND) and v.sub == LOITER
        await asyncio.sleep(1.0)
        await d.action.hold()  # asked for: the user taking over
        await asyncio.sleep(5.5)
        assert (v.main, v.sub) == (AUTO, LOITER) and fleet.dyn.armed[0]

    fly(scenario)


async def _not(awaitable) -> bool:
    return not await awaitable


@pytest.mark.slow
def test_failure_injection_refused_unless_enabled_and_bad_input_ignored():
    async def scenario(fleet, d):
        from mavsdk.asyncio.plugins.failure import FailureError

        with pytest.raises(FailureError):
            await d.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 0)
        assert fleet.dyn.motor_ok.all()
        # Garbage and a setpoint with NaN do not crash the vehicle.
        port = fleet.endpoints[0][1]
        import socket

        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(b"\xfd\x09\x00\x00\x00garbage-not-mavlink", ("127.0.0.1", port))
        s.close()
        await asyncio.sleep(0.5)
        assert await d.system.is_connected()

    fly(scenario)


@pytest.mark.slow
def test_geofence_upload_and_breach_action():
    from mavsdk.asyncio.plugins.geofence import FenceType, GeofenceAsync, GeofenceData, Point, Polygon

    from planner.geodesy import local_to_latlon

    async def scenario(fleet, d):
        await d.refresh()
        lat0, lon0, _ = fleet.origin
        home = fleet.local_origin[0]
        # A 20 m square around the vehicle's home (sim frame: x north, y east = heading 0 show frame y, x).
        square = np.array([[-10, -10], [10, -10], [10, 10], [-10, 10]], float) + [home[1], home[0]]
        latlon = local_to_latlon(square, lat0, lon0, 0.0)
        fence = GeofenceData([Polygon([Point(float(a), float(b)) for a, b in latlon], FenceType.INCLUSION)], [])
        await GeofenceAsync(d.system).upload_geofence(fence)
        assert len(fleet.vehicles[0].fence) == 4
        await d.param.set_param_int("GF_ACTION", 5)  # land on breach
        await d.up(4.0)
        await d.refresh()
        p = d._pos.position
        await d.off.set_position_ned(PositionNedYaw(p.north_m, p.east_m, p.down_m, 0.0))
        await d.off.start()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 12 and fleet.vehicles[0].sub != LAND:  # fly north out of the fence
            await d.off.set_position_ned(PositionNedYaw(p.north_m + 30, p.east_m, p.down_m, 0.0))
            await asyncio.sleep(0.05)
        v = fleet.vehicles[0]
        assert v.fence_breached and (v.main, v.sub) == (AUTO, LAND)
        assert any("Geofence violated" in text for _, _, text in v.texts)
        assert fleet.dyn.pos[0, 0] - home[0] < 14  # caught near the edge, not at the setpoint

    fly(scenario)


@pytest.mark.slow
def test_messages_and_rates_match_the_recorded_px4_session():
    """The API-link streams MAVSDK uses, at PX4's rates (recorded session, ../shared/data/px4/)."""
    import collections
    import gzip
    import socket as socketlib

    from conftest import SHARED
    from pymavlink.dialects.v20 import ardupilotmega as mav

    recorded, span = collections.Counter(), [None, None]
    with gzip.open(SHARED / "data" / "px4" / "px4-sih-offboard-session.jsonl.gz", "rt") as fh:
        for line in fh:
            r = json.loads(line)
            if r.get("dir") == "px4->gcs":
                recorded[r["msg"]] += 1
                span[0] = r["t"] if span[0] is None else span[0]
                span[1] = r["t"]
    wall = span[1] - span[0]
    px4_rate = {k: n / wall / 0.918 for k, n in recorded.items()}  # the recording ran at 0.918 x real time

    sim = SimFleet(1).start()
    try:
        port = sim.endpoints[0][1]
        s = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_DGRAM)
        s.settimeout(0.5)
        parser = mav.MAVLink(None, 245, 190)
        s.sendto(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav.MAVLink(None, 245, 190)), ("127.0.0.1", port))
        seen, t0 = collections.Counter(), time.monotonic()
        while time.monotonic() - t0 < 6.0:
            try:
                data = s.recv(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                seen[m.get_type()] += 1
        s.close()
    finally:
        sim.stop()
    ours = {k: n / 6.0 for k, n in seen.items()}
    for name in (
        "HEARTBEAT",
        "SYS_STATUS",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "ATTITUDE",
        "GPS_RAW_INT",
        "ALTITUDE",
        "VFR_HUD",
    ):
        assert name in recorded and name in ours, name
        assert ours[name] == pytest.approx(px4_rate[name], rel=0.35), (name, ours[name], px4_rate[name])
    assert "BATTERY_STATUS" in ours and "HOME_POSITION" in ours and "EXTENDED_SYS_STATE" in ours


@pytest.mark.slow
def test_nan_setpoints_and_commands_for_other_components_are_ignored():
    """PX4 drops setpoints with NaN in the fields it is told to use and commands not meant for it."""
    import socket as socketlib

    from pymavlink.dialects.v20 import ardupilotmega as mav

    sim = SimFleet(1).start()
    try:
        port = sim.endpoints[0][1]
        out = mav.MAVLink(None, 245, 190)
        s = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_DGRAM)
        s.settimeout(0.3)
        send = lambda m: s.sendto(m.pack(out), ("127.0.0.1", port))  # noqa: E731
        send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        nan = float("nan")
        send(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111111000, nan, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        send(mav.MAVLink_command_long_message(1, 42, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        send(mav.MAVLink_command_long_message(7, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        time.sleep(0.5)
        v = sim.vehicles[0]
        assert v.offboard_sp is None and v.last_setpoint < 0  # the NaN setpoint was dropped
        assert not sim.dyn.armed[0]  # neither arm command was for this autopilot
        send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        deadline = time.monotonic() + 2
        while not sim.dyn.armed[0] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert sim.dyn.armed[0]  # the one addressed to it is obeyed
        s.close()
    finally:
        sim.stop()


@pytest.mark.slow
def test_broadcast_pings_are_answered_to_their_sender_and_damaged_ones_dropped():
    """PX4 answers a PING addressed to everyone with one addressed to the sender; the simulator
    reads PINGs straight from their bytes (a GCS sends thousands at once), so check the frames."""
    import socket as socketlib

    from pymavlink.dialects.v20 import ardupilotmega as mav

    sim = SimFleet(1).start()
    try:
        port = sim.endpoints[0][1]
        out, parser = mav.MAVLink(None, 245, 190), mav.MAVLink(None, 245, 190)
        s = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_DGRAM)
        s.settimeout(0.3)
        pings = [(1734000000000000, 0), (1734000000000123, 77), (0, 2**32 - 1)]  # payloads trimmed to 7, 9, 12 bytes
        for time_usec, seq in pings:
            s.sendto(mav.MAVLink_ping_message(time_usec, seq, 0, 0).pack(out), ("127.0.0.1", port))
        s.sendto(mav.MAVLink_ping_message(5, 5, 1, 1).pack(out), ("127.0.0.1", port))  # a reply to someone: no answer
        damaged = bytearray(mav.MAVLink_ping_message(9, 9, 0, 0).pack(out))
        damaged[-1] ^= 0xFF
        bad_before = sim.bad_packets
        s.sendto(bytes(damaged), ("127.0.0.1", port))
        replies, end = [], time.monotonic() + 2.0
        while time.monotonic() < end and len(replies) < 4:
            try:
                data = s.recv(65535)
            except TimeoutError:
                continue
            replies += [m for m in parser.parse_buffer(data) or [] if m.get_type() == "PING"]
        s.close()
        assert [(m.time_usec, m.seq, m.target_system, m.target_component) for m in replies] == [
            (t, q, 245, 190) for t, q in pings
        ]
        assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in replies)
        assert sim.bad_packets == bad_before + 1
    finally:
        sim.stop()


def test_wind_pushes_and_the_controller_holds():
    from fleet.sim.dynamics import Quadrotors

    q = Quadrotors(2)
    q.armed[:] = True
    q.sp_pos[:] = [[0, 0, -10], [5, 0, -10]]
    q.step(250 * 6)
    q.wind[0] = [6.0, 0, 0]  # a 6 m/s gust on vehicle 0 only
    q.step(50)
    pushed = q.pos[0, 0] - 0.0
    q.step(250 * 8)
    assert pushed > 0.01  # it is pushed downwind...
    assert abs(q.pos[0, 0]) < 0.3 and abs(q.pos[1, 0] - 5) < 0.05  # ...and the integrator brings it back


def test_from_the_ground_a_vehicle_reaches_a_point_in_any_direction():
    """Asked from the ground for a point off to the side (what Hold or a goto does), every vehicle
    lifts off level, then flies there; before, a diagonal target left it tilted on the ground,
    its rotors clipped into pure yaw."""
    from fleet.sim.dynamics import Quadrotors

    bearings = np.radians(np.arange(0, 360, 22.5))
    heights = np.array([0.5, 2.0, 5.0, 10.0])
    b, h = np.meshgrid(bearings, heights)
    targets = np.column_stack([8 * np.cos(b.ravel()), 8 * np.sin(b.ravel()), -h.ravel()])
    q = Quadrotors(len(targets))
    q.armed[:] = True
    q.sp_pos[:] = targets
    q.step(250 * 12)
    assert np.abs(q.pos - targets).max() < 0.1
    assert np.abs(q.vel).max() < 0.1


@pytest.mark.slow
def test_link_impairment_loss_and_latency():
    """Test-side impairment on one vehicle: half its packets lost, the rest 300 ms late."""
    import socket as socketlib

    from pymavlink.dialects.v20 import ardupilotmega as mav

    def listen(sim, seconds):
        s = socketlib.socket(socketlib.AF_INET, socketlib.SOCK_DGRAM)
        s.settimeout(0.05)
        heartbeat = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav.MAVLink(None, 245, 190))
        t0, first, count = time.monotonic(), None, 0
        while time.monotonic() - t0 < seconds:
            s.sendto(heartbeat, ("127.0.0.1", sim.endpoints[0][1]))  # like a GCS, 20 Hz here so loss cannot hide us
            try:
                s.recv(65535)
            except TimeoutError:
                continue
            first = first if first is not None else time.monotonic() - t0
            count += 1
        s.close()
        return first, count

    clean = SimFleet(1, stream_scale=0.2).start()
    try:
        _, baseline = listen(clean, 3.0)
    finally:
        clean.stop()
    bad = SimFleet(1, stream_scale=0.2)
    bad.vehicles[0].impairment.loss, bad.vehicles[0].impairment.latency_s = 0.5, 0.3
    bad.start()
    try:
        first, impaired = listen(bad, 3.0)
    finally:
        bad.stop()
    assert first is not None and first >= 0.25  # nothing arrives before the latency
    assert 0.25 * baseline < impaired < 0.75 * baseline  # about half is lost (both directions count)
