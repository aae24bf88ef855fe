"""The simulator behaves as PX4 does where a show feels it (measured on PX4 SITL, see
../shared/reference/px4-sitl.md), and preflight prepares drones so that PX4 clamps nothing."""

from __future__ import annotations

import asyncio
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from fleet import show_runner
from fleet.show_runner import Fleet, PreflightError
from fleet.sim.px4 import CONTROL_HZ, SimFleet, _float32_homes
from fleet.simulated import fleet_for_show
from fleet.vehicle_params import Envelope
from planner.frame import Frame
from planner.show import plan_show
from planner.spec import parse_spec

pytestmark = pytest.mark.timeout(240)

#: Four drones, a ring 12 m up, down at 2.5 m/s: faster than PX4's default MPC_Z_VEL_MAX_DN.
SPEC = """
[show]
name = "ring of four"
[fleet]
drones = 4
grid_spacing_m = 3.0
[limits]
v_z_mps = 2.5
[[formation]]
kind = "shape"
shape = "ring"
drones = 4
size_m = 8
center_m = [0.0, 0.0, 16.0]
hold_s = 1
"""


@pytest.fixture(scope="module")
def ring():
    return plan_show(parse_spec(SPEC, Path("ring.toml")))


def fly(show, flights=1, envelope=None, before=None, gps="rtk"):
    """Fly the show ``flights`` times on one simulator boot; per flight: (record, the sim's logs)."""
    sim, urls = fleet_for_show(show, gps=gps)
    sim.start()

    async def main():
        out = []
        for _ in range(flights):
            fleet = Fleet(show, urls, envelope=envelope)
            try:
                await fleet.connect()
                if before:
                    before(sim)
                await fleet.preflight()
                await fleet.start()
                sim_t0 = sim.now() + (fleet.t0 - fleet.clock.now())
                try:
                    await fleet.stream()
                finally:
                    await fleet.finish()
                out.append((fleet.record, sim_t0, [list(v.log) for v in sim.vehicles], dict(sim.vehicles[0].params)))
            finally:
                await fleet.close()
        return out

    try:
        return asyncio.run(main()), sim
    finally:
        sim.stop()


def liftoff_delay_s(show, logs, sim_t0: float) -> float:
    """How much later than planned the drones rose 0.5 m above the ground (worst drone)."""
    z_plan = show.trajectory.sample(np.arange(0.0, 10.0, 0.01))[:, :, 2] - show.slots_m[None, :, 2]
    planned = np.argmax(z_plan.max(axis=1) > 0.5) * 0.01
    flown = [next(row.t_s for row in log if row.t_s > sim_t0 and -row.pos_ned_m[2] > 0.5) - sim_t0 for log in logs]
    return max(flown) - planned


def descent_flown_mps(logs) -> float:
    """The median descent speed flown while the plan descends at 2.2 m/s or faster (all drones)."""
    speeds = []
    for log in logs:
        t = np.array([row.t_s for row in log])
        sp = np.array([row.setpoint_ned_m[2] for row in log])
        planned = np.gradient(sp, t)
        speeds += [row.vel_ned_mps[2] for row, v in zip(log, planned) if v >= 2.2]
    return float(np.median(speeds))


@pytest.mark.slow
def test_with_px4_defaults_the_descent_is_clamped_and_the_liftoff_late(ring, monkeypatch):
    """What PX4 SITL did with its default parameters, so that it cannot come back unseen."""
    monkeypatch.setattr(show_runner, "requirements", lambda *a: [])  # a preflight that sets no limits
    # The vehicles as PX4 flies them, not the GCS's bubbles taking the lagging drones out.
    monkeypatch.setattr(show_runner, "bubble_radius_m", lambda *a: 0.0)

    def px4_ramp(sim):
        for v in sim.vehicles:
            assert v.params["MPC_Z_VEL_MAX_DN"] == 1.5 and v.params["MPC_TKO_RAMP_T"] == 3.0

    [(record, sim_t0, logs, _)], _ = fly(ring, before=px4_ramp)
    assert descent_flown_mps(logs) == pytest.approx(1.5, abs=0.1)  # the show descends at 2.5 m/s
    assert liftoff_delay_s(ring, logs, sim_t0) > 0.8
    assert record.tracking_error().max() > 0.5
    assert any(a.kind == "off_plan" and a.t_s < 4.0 for a in record.alerts)  # during the takeoff


@pytest.mark.slow
def test_prepared_drones_track_land_on_their_slots_and_fly_again_without_a_reboot(ring):
    flights, sim = fly(ring, flights=2)
    for k, (record, sim_t0, logs, params) in enumerate(flights):
        assert params["MPC_Z_VEL_MAX_DN"] >= 3.0 and params["MPC_TKO_RAMP_T"] == 0.0
        assert descent_flown_mps(logs) > 2.2  # the show's 2.5 m/s, flown
        assert abs(liftoff_delay_s(ring, logs, sim_t0)) < 0.3
        assert record.tracking_error().max() < 0.3, k
        assert not record.alerts, record.alerts
        end = np.stack(record.flown_m)[-1]
        assert np.linalg.norm(end[:, :2] - ring.landing_slots_m[:, :2], axis=1).max() < 0.3
    # PX4 goes back to OFFBOARD after "Disarmed by landing", where it cannot arm: the second
    # preflight put every drone in Hold first, and said so.
    second = flights[1][0]
    assert sum("switched to HOLD so it can arm" in e for e in second.events) == ring.drones
    assert not sim.dyn.armed.any()


@pytest.mark.slow
def test_a_drifted_height_estimate_and_air_drag_do_not_make_the_takeoff_late(ring):
    """As on PX4 SITL: once armed, the drones' height estimates drift from where preflight found
    them (there: up 0.25-0.5 m before T), and SIH's drag (1/s) holds a climb back. Each drone takes
    its estimate as the ground just before T, holds under it until then (PX4 rises to a setpoint
    above its estimate), and the fleet's drag is fed forward: the takeoff tracks its plan from T,
    and the end knows them down. Without the new ground the worst drone tracked 0.23 m, without the
    drag fed forward 0.27 m."""
    drift = np.array([-0.4, 0.4, -0.4, 0.4])  # NED: two estimates above their drones, two below

    def drifting_once_armed(sim):
        sim.dyn.af = replace(sim.dyn.af, linear_drag=sim.dyn.af.mass_kg * 1.0)

        async def drift_when_armed():
            while not sim.dyn.armed.all():
                await asyncio.sleep(0.02)
            sim.estimate_bias[:, 2] = drift
            sim.estimate_error[:, 2] += drift

        sim.drifting = asyncio.get_running_loop().create_task(drift_when_armed())  # (held: not collected)

    [(record, sim_t0, logs, _)], _ = fly(ring, before=drifting_once_armed, envelope=Envelope(drag_per_s=1.0))
    early = max(-row.pos_ned_m[2] for log in logs for row in log if row.t_s < sim_t0)
    assert early < 0.05  # nobody rose before T (held level with the ground, the sunk two hopped 0.26 m)
    assert abs(liftoff_delay_s(ring, logs, sim_t0)) < 0.3
    assert record.tracking_error().max() < 0.18
    assert not record.alerts, record.alerts
    # Down on the ground their estimates took at T, so LAND did not wait out the settling time.
    assert record.t_s[-1] < ring.duration_s + show_runner.SETTLE_S / 2


@pytest.mark.slow
def test_preflight_judges_a_battery_by_a_fresh_report_not_the_last_one_heard(ring):
    """MAVSDK keeps the last battery it heard (BATTERY_STATUS or SYS_STATUS; 0 % before any): a GCS
    busy enough to reach the battery check before the next report came must not refuse a charged
    drone on a stale reading."""
    sim, urls = fleet_for_show(ring)
    v = sim.vehicles[0]
    v.battery_override = 0.2
    sim.start()

    async def main():
        fleet = Fleet(ring, urls)
        try:
            await fleet.connect()
            deadline = fleet.clock.deadline(10.0)
            while not fleet.sessions[0].telemetry.battery_pct == 20.0 and not deadline.passed():
                await asyncio.sleep(0.1)
                fleet.refresh_status()
            assert fleet.sessions[0].telemetry.battery_pct == 20.0  # heard low
            v.battery_override = None  # charged, its next reports due after preflight's checks (3.7 s)
            v.next_send["BATTERY_STATUS"] = v.next_send["SYS_STATUS"] = sim.now() + 5.0
            await fleet.preflight()
            return fleet.sessions[0].telemetry.battery_pct
        finally:
            await fleet.close()

    try:
        assert asyncio.run(main()) > 60.0
    finally:
        sim.stop()


@pytest.mark.slow
def test_preflight_refuses_a_show_faster_than_the_fleet_allows_naming_drone_and_parameter(ring):
    with pytest.raises(PreflightError) as info:
        fly(ring, envelope=Envelope(z_vel_down_mps=2.0))
    message = str(info.value)
    assert "MPC_Z_VEL_MAX_DN must be at least 3 for limits.v_z_mps 2.5" in message  # said once for all four
    assert ": drones 1 to 4" in message and "lower limits.v_z_mps" in message


def test_a_plain_fix_reports_px4_sitls_accuracy_and_its_estimate_wanders_unlike_rtk():
    """PX4 SITL's GPS (a 3D fix reporting 0.9 m and 1.78 m) moves the estimate decimetres off the
    truth; RTK a centimetre (and SIH's heading estimate wanders by degrees). The accuracy goes out in GPS_RAW_INT as PX4 sends its receiver's."""
    sim = SimFleet(2, gps="3d")
    try:
        sim.vehicles[1].gps = "rtk"
        sim.dyn.pos[:, 2] = -10.0  # in the air
        walk = []
        for _ in range(3000):  # a minute at the control rate
            sim._wander(1.0 / CONTROL_HZ)
            walk.append(sim.estimate_error.copy())
        spread = np.std(walk, axis=0)
        heading = np.degrees(np.abs(sim.dyn.heading_error))
        assert heading[1] < 5.0  # RTK drones keep their compass's heading; SIH's drifted 10-26 degrees
        assert 0.08 < spread[0, :2].min() and spread[0, :2].max() < 0.3 and 0.12 < spread[0, 2] < 0.45
        assert spread[1].max() < 0.03
        raw = [sim._stream_message(v, "GPS_RAW_INT") for v in sim.vehicles]
        assert (raw[0].fix_type, raw[0].h_acc, raw[0].v_acc) == (3, 900, 1780)
        assert (raw[1].fix_type, raw[1].h_acc, raw[1].v_acc) == (6, 20, 30)
        sim._inject(sim.vehicles[1], mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_WRONG, 0)
        assert sim.vehicles[1].gps == "3d"  # RTK corrections lost
    finally:
        sim.stop()


@pytest.mark.slow
def test_a_fleet_on_a_plain_fix_is_refused_and_flown_when_vouched_for_its_error_unseen_by_the_gcs(ring):
    """Drones that know their position to 1.78 m cannot keep a 1.5 m show's bubbles: refused,
    naming the accuracy and the fix. Vouched for (as PX4 SITL needs), the show flies, and the
    wander of each estimate moves the drones themselves off their plans where the GCS cannot
    see it: the promise in the air depends on the position source."""
    with pytest.raises(PreflightError) as info:
        fly(ring, gps="3d")
    message = str(info.value)
    assert "its position is known to 1.78 m (3D fix)" in message and ": drones 1 to 4" in message
    assert "fly it on RTK" in message
    [(record, sim_t0, logs, _)], sim = fly(ring, gps="3d", envelope=Envelope(position_error_m=0.1))
    assert not [a for a in record.alerts if a.kind == "bubble_left"]
    seen = record.tracking_error().max()  # estimate against plan, as the GCS sees it
    true_off = []
    for log in logs:
        truth = np.array([row.pos_ned_m for row in log if row.t_s > sim_t0 + 8 and row.armed])
        setp = np.array([row.setpoint_ned_m for row in log if row.t_s > sim_t0 + 8 and row.armed])
        true_off.append(np.linalg.norm(truth - setp, axis=1).max())
    assert max(true_off) > 0.2 and seen < 0.5


def test_homes_are_rounded_as_px4_sitls_float32_home_parameters():
    homes = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [100.0, -250.0, 0.0], [1234.5, 987.6, 0.0]])
    got = _float32_homes(homes, Frame().origin)
    off = np.linalg.norm(got[:, :2] - homes[:, :2], axis=1)
    assert off.max() < 0.3 and off.max() > 0.01  # as measured: up to about 0.2 m


@pytest.mark.slow
def test_dls_fly_sim_speaks_in_a_few_lines_and_writes_its_report(ring, tmp_path):
    """The command a user types: MAVSDK's own log goes to the flight folder, not the terminal."""
    import json
    import subprocess
    import sys

    from planner import showfile

    show_path = tmp_path / "ring.dls"
    show_path.write_bytes(showfile.dumps(ring))
    done = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "fly", str(show_path), "--sim", "-o", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=200,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert len(lines) < 15, lines
    report = json.loads((tmp_path / "out" / "flight.json").read_text())
    assert report["tracking_rms_m"]["max"] < 0.3 and report["touchdown_error_m"] < 0.3 and report["alert_count"] == 0
    tracks = np.load(tmp_path / "out" / "tracks.npz")  # the flown log behind those figures
    assert tracks["flown_m"].shape == tracks["planned_m"].shape == (len(tracks["t_s"]), ring.drones, 3)
    assert "Armed by external command" in (tmp_path / "out" / "mavsdk.log").read_text()
