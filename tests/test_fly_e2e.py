"""Flying planned shows through MAVSDK against simulated PX4-like drones, end to end."""

from __future__ import annotations

import asyncio
import time
from dataclasses import replace

import numpy as np
import pytest
from conftest import SHOWS
from pymavlink.dialects.v20 import ardupilotmega as mav

from fleet import stream_rate
from fleet.alerts import LINK_ALERT_S
from fleet.bubbles import HARD_CLEARANCE_M
from fleet.frames import ned_to_show
from fleet.lights import colour_summary, max_per_second
from fleet.networks import DroneId
from fleet.service import FleetService
from fleet.shards import ShardedFleet, shard
from fleet.show_runner import Fleet, PreflightError
from fleet.sim.px4 import AUTO, LOITER
from fleet.simulated import fleet_for_show
from fleet.stream_rate import StreamTooSlow
from gcs.console.app import REFRESH_HZ, ConsoleApp
from planner.descent import column_distance
from planner.lights import LightProgram
from planner.sampling import min_spacing
from planner.show import plan_show
from planner.spec import load_spec

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def digits():
    return plan_show(load_spec(SHOWS / "numbers.toml"))


def run(show, body, workers=None, bubble_m=None, networks=None, **sim_options):
    """``networks``: each vehicle's network (system ids count from 1 on each)."""
    ids = None if networks is None else [DroneId(n, networks[:k].count(n) + 1) for k, n in enumerate(networks)]
    sim, urls = fleet_for_show(show, ids=ids, **sim_options)
    sim.start()

    async def main():
        if workers is None:
            fleet = Fleet(show, urls, bubble_m=bubble_m, networks=networks)
        else:
            fleet = ShardedFleet(show, urls, workers=workers, bubble_m=bubble_m, networks=networks)
        try:
            await fleet.connect()
            return await body(fleet, sim)
        finally:
            await fleet.close()

    try:
        return asyncio.run(main()), sim
    finally:
        sim.stop()


def closest_airborne(flown_m: np.ndarray) -> float:
    """The least distance between two of these flown rows ((ticks, rows, 3)) while both were more
    than 0.5 m up, over the whole flight."""
    return min(min_spacing(p[(p[:, 2] > 0.5) & np.isfinite(p).all(axis=1)]) for p in flown_m)


def blinking(show, period_s: float = 0.68):
    """The show with its lights blinking white in every hold: a step on, a step off, each period.
    The steps fall on every phase of the 50 fps frame grid against the 20 Hz ticks (0.34 s apart)."""
    program = show.lights
    keys = [(t, program.colors_rgb[k]) for k, t in enumerate(program.times_s)]
    white = np.full_like(program.colors_rgb[0], 255)
    for phase in (p for p in show.phases if p.kind == "hold"):
        for a in np.arange(phase.start_s + 0.22, phase.end_s - period_s, period_s):
            b = a + period_s / 2
            keys += [(a, program.evaluate(a)), (a, white), (b, white), (b, program.evaluate(b))]
    keys.sort(key=lambda key: key[0])  # stable: each step's before comes first
    return replace(show, lights=LightProgram(np.array([t for t, _ in keys]), np.stack([c for _, c in keys])))


@pytest.mark.slow
def test_sixteen_drones_fly_the_digits_show(digits):
    """With its lights blinking in the holds: steps are sent at their instant, not at a tick."""
    digits = blinking(digits)

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        clock["sim_t0"] = sim.now() + (fleet.t0 - time.monotonic())  # sim time when the show clock reads 0
        try:
            await fleet.stream()
        finally:
            await fleet.finish()
        return fleet.record

    clock = {}
    record, sim = run(digits, body)
    assert len(record.slot_of_drone) == 16
    assert record.tracking_error().max() < 0.5
    assert record.min_flown_separation() >= 1.5
    # Every drone landed and disarmed on the slot the plan gave it (drones are interchangeable, so
    # that need not be the slot it took off from).
    assert not sim.dyn.armed.any() and np.allclose(sim.dyn.pos[:, 2], 0.0, atol=0.05)
    from fleet.frames import show_to_ned

    landing = show_to_ned(digits.landing_slots_m, digits.frame.heading_deg)
    for v in sim.vehicles:
        assert np.linalg.norm(sim.dyn.pos[v.index, :2] - landing[record.slot_of_drone[v.sysid], :2]) < 0.5
    # The colours the vehicles showed in each hold are the program's (before its first blink).
    for phase in (p for p in digits.phases if p.kind == "hold"):
        when = phase.start_s + 0.1
        program = digits.lights.evaluate(when)
        for v in sim.vehicles:
            slot = record.slot_of_drone[v.sysid]
            seen = min(v.log, key=lambda row: abs(row.t_s - (clock["sim_t0"] + when))).led_rgb
            assert np.abs(np.array(seen, int) - program[slot].astype(int)).max() <= 8, (phase.name, v.sysid)
    assert max(record.start_skew_s.values()) < 0.1
    # The lights went out on PX4's actuator outputs (preflight assigned the Disabled ones), and the
    # colours PX4 reported its outputs showing follow the plan: within 4/255 after one frame at
    # 99 % of the samples or more, every drone seen, none sent more than its 10 commands a second.
    assert all(v.params["PWM_MAIN_FUNC5"] == 301 and v.params["PWM_MAIN_FUNC7"] == 303 for v in sim.vehicles)
    lights = colour_summary(record.colours)
    assert lights["share_within"] >= 0.99 and len(lights["per_drone"]) == 16, lights
    assert all(d["samples"] > 2 * digits.duration_s for d in lights["per_drone"].values())  # 4 Hz reports
    assert max(max_per_second(t) for t in record.light_times.values()) <= 10
    assert record.leds_sent < 16 * digits.duration_s * 10
    assert all(v.led == (0, 0, 0) for v in sim.vehicles)  # dark on the ground, though PX4 keeps them prearmed
    # Preflight slowed the streams a show does not use on every drone, not the tracking stream.
    for v in sim.vehicles:
        slowed = {
            k: round(v.interval[k], 3)
            for k in ("ATTITUDE", "GLOBAL_POSITION_INT", "ALTITUDE", "VFR_HUD", "GPS_RAW_INT", "BATTERY_STATUS")
        }
        assert slowed == {
            "ATTITUDE": 5.0,
            "GLOBAL_POSITION_INT": 5.0,
            "ALTITUDE": 1.0,
            "VFR_HUD": 1.0,
            "GPS_RAW_INT": 1.0,
            "BATTERY_STATUS": 1.0,
        }
        assert v.interval["LOCAL_POSITION_NED"] == 15.0  # PX4's 30 Hz at the simulator's stream scale of 0.5


@pytest.mark.slow
def test_a_fleet_sharded_over_worker_processes_flies_as_one(digits):
    """Two MAVLink networks with the same system ids (1-8 on each), one GCS process each: one
    ground setup, one show clock, one snapshot; drones named by show-wide numbers."""
    seen = {}

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 12.0)
        seen["snapshot"] = fleet.snapshot()
        assert await fleet.abort_to_ground()  # planned here for every worker's drones at once
        await task
        return await fleet.finish()

    # On the shared 2-core CI machine a starved simulator lags its plan by up to 1 m in fast moves
    # (the snapshot below allows that): bubbles of 1 m, as an operator would set on such a machine.
    record, sim = run(digits, body, workers=2, bubble_m=1.0, networks=[0] * 8 + [1] * 8)
    assert [v.sysid for v in sim.vehicles] == [*range(1, 9), *range(1, 9)]
    assert sorted(s.sysid for s in seen["snapshot"]) == [*range(1, 9), *range(1001, 1009)]
    assert all(s.armed and s.link_age_s < 1.0 and s.tracking_error_m < 1.0 for s in seen["snapshot"]), (
        seen["snapshot"],
        record.alerts,
        record.events,
    )
    assert sorted(record.slot_of_drone.values()) == list(range(16))  # one assignment over all workers
    assert max(record.start_skew_s.values()) < 0.1  # one T for every worker
    assert record.tracking_error().max() < 0.5
    assert record.min_flown_separation() >= 1.5  # across workers too: tracks merged on one clock
    assert not sim.dyn.armed.any() and np.allclose(sim.dyn.pos[:, 2], 0.0, atol=0.05)
    from fleet.frames import show_to_ned

    ground = show_to_ned(digits.landing_slots_m, digits.frame.heading_deg)[:, :2]
    landed = sim.dyn.pos[:, :2]
    assert np.linalg.norm(landed[:, None] - ground[None], axis=2).min(axis=1).max() < 0.5  # each on a ground slot
    assert _ground_spacing(sim) >= digits.limits.min_separation_m - 0.3


def test_every_worker_is_heard_however_many_are_silent(digits):
    """Replies from workers beyond the loop's executor threads arrive while the others say
    nothing (as workers whose show has ended): their pipes are read on threads of their own."""
    import multiprocessing
    from concurrent.futures import ThreadPoolExecutor

    from fleet.shards import _Worker

    async def main():
        asyncio.get_running_loop().set_default_executor(ThreadPoolExecutor(max_workers=2))
        fleet = ShardedFleet(digits, [])
        ctx = multiprocessing.get_context("spawn")
        fleet.workers = [_Worker(ctx, digits, [], 20.0, fleet._on_state) for _ in range(4)]
        try:
            asked = fleet.workers[2:]  # the first two stay silent
            return await asyncio.wait_for(asyncio.gather(*(w.request("rate") for w in asked)), 60.0)
        finally:
            for w in fleet.workers:
                w.stop()

    rates = asyncio.run(main())
    assert len(rates) == 2 and all(r != r for r in rates)  # NaN: no stream yet


def test_shards_are_contiguous_and_near_equal():
    parts = shard(list(range(250)), 3)
    assert [len(p) for p in parts] == [83, 84, 83] and sum(parts, []) == list(range(250))
    assert shard([7, 8], 2) == [[7], [8]]


@pytest.mark.slow
def test_abort_mid_show_lands_everyone_and_status_alerts_name_the_drone(digits):
    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 10.0)
        sim.vehicles[2].battery_override = 0.2  # drone 3's battery sags
        with sim.lock:
            sim._set_mode(sim.vehicles[11], AUTO, LOITER)  # a pilot switches drone 12 to Hold
        await asyncio.sleep(6.0)
        assert (sim.dyn.pos[:, 2] < -3).any()  # up in the air
        fleet.abort()
        await task
        await fleet.land_all()
        await fleet._wait_disarmed()
        return fleet.record

    record, sim = run(digits, body)
    assert not sim.dyn.armed.any()
    assert np.allclose(sim.dyn.pos[:, 2], 0.0, atol=0.05)
    by_kind = {(a.kind, a.sysid): a for a in record.alerts}
    battery = by_kind[("battery_low", 3)]
    # Drone 12 stops following: its mode comes with the next HEARTBEAT (1 Hz), and mid-transition
    # its bubble may trip first; either takes it out of the show, named and critical.
    left = by_kind.get(("left_offboard", 12)) or by_kind[("bubble_left", 12)]
    assert battery.detail == "battery 20 % (below 30 %)" and battery.severity == "warning"
    assert left.severity == "critical" and (left.kind == "bubble_left" or left.detail == "left OFFBOARD, now HOLD")
    assert 10.0 <= battery.t_s <= 12.5 and 10.0 <= left.t_s <= 12.5  # within 2.5 s
    assert {a.sysid for a in record.alerts} == {3, 12}  # no one else raised an alarm


@pytest.mark.slow
@pytest.mark.parametrize("drone, hold_s, outcome", [(1, 5.0, "lands"), (3, 5.0, "flies out"), (3, 0.0, "aborts")])
def test_a_drone_px4_lands_itself_is_a_column_kept_clear_or_flown_out_in_its_failsafe_hold(
    digits, drone, hold_s, outcome
):
    """A battery gone empty mid-hold: PX4's failsafe (COM_LOW_BAT_ACT, Land as preflight sets it)
    holds the drone COM_FAIL_ACT_T, then lands it where it is. Where nobody's plan comes near that
    column, it lands so and the show goes on (drone 1); where someone's does (drone 3, above
    others), the GCS takes it over in the hold and flies it out on a certified way; with no hold
    (COM_FAIL_ACT_T 0) PX4 lands it at once, whatever the GCS says, and the show aborts clear of
    its column. It is never a drone hovering in the way."""

    async def body(fleet, sim):
        sim.vehicles[drone - 1].params["COM_FAIL_ACT_T"] = hold_s
        await fleet.preflight()
        assert sim.vehicles[drone - 1].params["COM_LOW_BAT_ACT"] == 2  # not SITL's Return
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 13.2)  # holding the '1' (13.9-15.9 s)
        sim.vehicles[drone - 1].battery_override = 0.0
        await asyncio.wait_for(task, 90.0)
        await fleet.finish()
        return fleet.record

    record, sim = run(digits, body)
    events = [e for e in record.events if f"drone {drone}:" in e]
    # Taken out as it left OFFBOARD, or by its bubble first.
    assert any(a.kind in ("left_offboard", "bubble_left") and a.sysid == drone for a in record.alerts)
    assert not any("hovers" in e for e in events), events
    said = {
        "lands": "PX4 lands it, its column clear",
        "flies out": "flies out of the show on a certified way",
        "aborts": "PX4 lands it, and another drone's plan passes",
    }
    assert any(said[outcome] in e for e in events), events
    assert any("the show aborts" in e for e in record.events) == (outcome == "aborts"), record.events
    # The others keep apart; from the one PX4 lands onto them, only once they are away (under
    # load its descent came 0.7 m from one before the abort's way down had moved it).
    flown = np.stack(record.flown_m)[:, [j for s, j in record.slot_of_drone.items() if s != drone]]
    assert closest_airborne(flown) >= HARD_CLEARANCE_M
    assert record.min_flown_separation() >= (0.3 if outcome == "aborts" else HARD_CLEARANCE_M)
    assert not sim.dyn.armed.any()


@pytest.mark.slow
def test_preflight_failure_names_the_drone(digits):
    async def body(fleet, sim):
        sim.vehicles[3].gps_ok = False
        sim.vehicles[8].battery_override = 0.3
        sim.vehicles[5].fence_capacity = 2  # the show's fence does not fit drone 6
        sim.vehicles[10].params["PWM_MAIN_FUNC6"] = 104  # drone 11's green output drives a motor
        take = sim.take_functions  # drone 13's output driver never takes its new functions
        sim.take_functions = lambda v: None if v.index == 12 else take(v)
        with pytest.raises(PreflightError) as info:
            await fleet.preflight()
        message = str(info.value)
        assert "drone 4: " in message and "drone 9: battery 30 %" in message
        assert "drone 6: the geofence upload failed" in message
        assert (
            "drone 11: PWM_MAIN_FUNC6 is 104 (Motor 4), the light's green needs 302 (Peripheral via Actuator Set 2); "
            "free that output or choose others with lights.outputs" in message
        )
        assert (
            "drone 13: its light's outputs PWM_MAIN5-7 did not follow a command in 3 s (PX4 reported "
            "900/900/900 µs; driven is 1000-2000 µs)" in message
        )
        assert "drone 1:" not in message  # the others' lights were driven within a second or so
        assert sim.vehicles[10].params["PWM_MAIN_FUNC6"] == 104  # an output in use is never taken
        assert sim.vehicles[0].params["PWM_MAIN_FUNC6"] == 302 and sim.vehicles[0].params["COM_PREARM_MODE"] == 2
        assert all(len(v.fence) == 4 for k, v in enumerate(sim.vehicles) if k != 5)  # the others hold it
        assert sim.vehicles[0].params["GF_ACTION"] == 5 and sim.vehicles[0].params["GF_MAX_VER_DIST"] > 0
        assert "\n" not in message
        states = {s.sysid: s for s in fleet.snapshot()}
        assert not states[4].gps_ok and states[9].battery_pct == pytest.approx(30) and states[1].gps_ok
        assert states[1].link_age_s < 1.0 and not states[1].armed

    run(digits, body)


@pytest.mark.slow
def test_a_silent_drone_raises_an_alert_the_show_goes_on_and_its_return_is_reported(digits, tmp_path):
    """And an operator's console attached to the flight shows the lost drone in its alerts and its
    table at its next refresh. Here it hovers too near another drone's plan, so the rest come
    down on a way down clear of its column; heard again, taken out, its return is still said."""

    def console_sees_it(app) -> bool:
        lost = any((e.alert.kind, e.alert.sysid) == ("link_lost", 6) for e in app.model.alerts)
        row = next((r for r in app.model.rows if r.sysid == 6), None)
        return lost and row is not None and row.kind == "lost" and app.model.rows[0].sysid == 6

    async def body(fleet, sim):
        service = FleetService(fleet, digits, tmp_path / "control.sock")
        await service.open()
        app = ConsoleApp(tmp_path / "control.sock")
        async with app.run_test(size=(120, 40)):
            try:
                return await flight(fleet, sim, app)
            finally:
                await service.close()

    async def flight(fleet, sim, app):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(10.0)
        cut = time.monotonic()
        sim.vehicles[5].impairment.outage_until = sim.now() + 1e9  # drone 6 stops answering
        while (
            not any((a.kind, a.sysid) == ("link_lost", 6) for a in fleet.record.alerts) and time.monotonic() - cut < 5
        ):
            await asyncio.sleep(0.05)
        alert_after = time.monotonic() - cut
        while not console_sees_it(app) and time.monotonic() - cut < 5:
            await asyncio.sleep(0.05)
        console_after = time.monotonic() - cut
        await asyncio.sleep(1.5)  # (Hold is asked for once, in case it hears: MAVSDK's retries)
        reached = sim.vehicles[5].datagrams_in
        await asyncio.sleep(2.5)
        reached = sim.vehicles[5].datagrams_in - reached
        sim.vehicles[5].impairment.outage_until = 0.0  # it comes back, after PX4's failsafe acted
        back = time.monotonic()
        while (
            not any((a.kind, a.sysid) == ("link_back", 6) for a in fleet.record.alerts) and time.monotonic() - back < 5
        ):
            await asyncio.sleep(0.05)
        fleet.abort()
        await task
        assert sim.vehicles[5].mode_name == "HOLD"
        # The show set COM_OBL_RC_ACT=5: the failsafe held it where it stopped, and the alert says so.
        assert any(
            a.kind == "link_back" and a.sysid == 6 and a.detail.endswith("mode HOLD") for a in fleet.record.alerts
        )
        await fleet.land_all()
        await fleet._wait_disarmed()
        taken_out = ("bubble_left", "link_lost", "left_offboard", "fence_predicted")
        others_out = [a for a in fleet.record.alerts if a.kind in taken_out and a.sysid != 6]
        return alert_after, console_after, others_out, reached

    # Bubbles of 1.5 m, as an operator would set on a starved machine: this is about the link (on
    # CI, 0.5 m bubbles tripped on lag alone and took the show down before the drone came back;
    # the way down past the lost drone tracked 0.93 m there).
    (alert_after, console_after, others_out, reached), sim = run(digits, body, bubble_m=1.5)
    # Silent past the link's threshold (telemetry comes at 10-50 Hz), then problems first: the lost
    # drone tops the console's table within a refresh (a loaded machine took 0.43 s).
    assert alert_after < LINK_ALERT_S + 0.5 and console_after < alert_after + 1.0 / REFRESH_HZ + 0.25
    # The rest flew their plan and the way down inside their bubbles: none of them was taken out.
    assert not others_out, others_out
    # Once lost it gets no setpoints, MAVSDK's own 20 Hz repeat of the last one included: in 2.5 s
    # only the Hold asked for (MAVSDK's retries), MAVSDK's heartbeats and pings reach it (12
    # measured; the repeat alone is 50 more).
    assert reached < 25
    assert not sim.dyn.armed.any()


@pytest.mark.slow
def test_emergencies_land_one_refuse_unconfirmed_kill_hold_all(digits):
    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(9.0)
        assert await fleet.land_one(3)  # mid-move: it finishes the move, then leaves on its way out
        with pytest.raises(Exception, match="confirmation"):
            await fleet.kill_one(4)
        end = time.monotonic() + 45
        while sim.dyn.armed[2] and time.monotonic() < end:
            await asyncio.sleep(0.2)
        landed_alone = not sim.dyn.armed[2] and sim.dyn.armed[[0, 1, 3]].all()
        separation = fleet.record.min_flown_separation()
        await fleet.hold_all()
        await task
        await asyncio.sleep(1.5)
        modes = {v.mode_name for v in sim.vehicles if sim.dyn.armed[v.index]}
        await fleet.land_all()
        await fleet._wait_disarmed()
        return landed_alone, modes, separation, fleet.record.events

    (landed_alone, modes, separation, events), sim = run(digits, body)
    assert landed_alone
    assert separation >= digits.limits.min_separation_m - 0.3  # it left without passing near anyone
    assert "land 3: leaves the show" in events[0] and "certified" in events[0], events
    assert modes == {"HOLD"}
    assert not sim.dyn.armed.any()


@pytest.mark.slow
def test_a_fleet_sharded_over_simulator_processes_is_one_fleet(digits, tmp_path, monkeypatch):
    """Past VEHICLES_PER_PROCESS the simulator runs in several processes (shards with their own
    system ids); the GCS sees one fleet, every drone on a slot, ids all distinct."""
    import gcs.fly
    from planner import showfile

    monkeypatch.setattr(gcs.fly, "VEHICLES_PER_PROCESS", 6)
    path = tmp_path / "digits.dls"
    path.write_bytes(showfile.dumps(digits))
    sim = gcs.fly.SimProcess(path, digits.drones)
    try:
        assert len(sim.procs) == 3 and len(sim.ports) == 16

        async def main():
            fleet = Fleet(digits, sim.urls)
            try:
                await fleet.connect()
                await fleet.preflight()
                return sorted(s.sysid for s in fleet.sessions), dict(fleet.record.slot_of_drone)
            finally:
                await fleet.close()

        sysids, slots = asyncio.run(main())
    finally:
        sim.stop()
    assert sysids == list(range(1, 17))
    assert sorted(slots.values()) == list(range(16))


def test_shard_arguments_are_checked():
    from gcs.cli import shard_range
    from planner.errors import InputError

    assert [shard_range(f"{k}/3", 16) for k in (1, 2, 3)] == [(0, 5), (5, 10), (10, 16)]
    assert shard_range(None, 16) == (0, 16)
    for bad in ("0/3", "4/3", "2", "a/b", "1/17"):
        with pytest.raises(InputError, match="--shard"):
            shard_range(bad, 16)


def test_ground_setup_names_a_drone_without_a_home_and_matches_the_rest():
    from fleet.show_runner import match_slots

    slots = np.array([[0.0, 0, 0], [3, 0, 0], [6, 0, 0]])
    homes = np.array([[6.1, 0, 0], [np.nan, np.nan, 0], [0.2, 0, 0], [2.9, 0.1, 0]])
    slot_of, problems = match_slots(homes, slots, [11, 12, 13, 14])
    assert slot_of == {0: 2, 2: 0, 3: 1}
    assert problems == ["drone 12: no home position yet"]
    far = homes.copy()
    far[3] = [3.0, 4.0, 0]
    assert match_slots(far, slots, [11, 12, 13, 14])[1][-1].startswith("drone 14: 4.0 m from the nearest free slot 1")


def test_a_preflight_refusal_says_a_problem_shared_by_many_drones_once_with_the_drones_as_runs():
    from fleet.show_runner import refusal

    timeout = "MPC_XY_VEL_MAX could not be read or set (TIMEOUT)"
    problems = [f"drone {n}: {timeout}" for n in [*range(49, 59), 1009, 1010]]
    problems += ["drone 3: battery 20 % is below 60 %", "the show needs 16 drones, 12 are connected"]
    assert str(refusal(problems)) == (
        f"preflight failed: {timeout}: drones 49 to 58, 1009 to 1010; drone 3: battery 20 % is below 60 %; "
        "the show needs 16 drones, 12 are connected"
    )


def _ground_spacing(sim) -> float:
    from scipy.spatial.distance import pdist

    return float(pdist(sim.dyn.pos[:, :2]).min())


@pytest.mark.slow
def test_abort_in_a_vertical_formation_lands_everyone_apart_on_a_certified_way_down(digits):
    """Aborting during the '1' (a vertical stroke: drones share columns) used to land them on
    each other; the way down keeps the separation in the air and on the ground. Sharded over two
    GCS processes: the coordinator plans the way down for both."""
    hold = next(p for p in digits.phases if p.name == "one")

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + hold.start_s + 0.5)
        assert await fleet.abort_to_ground()
        assert not await fleet.abort_to_ground()  # once is enough
        await task  # the stream ends when the way down has
        await fleet.finish()
        return fleet.record

    record, sim = run(digits, body, workers=2)
    assert not sim.dyn.armed.any() and np.allclose(sim.dyn.pos[:, 2], 0.0, atol=0.05)
    assert _ground_spacing(sim) >= digits.limits.min_separation_m - 0.3  # ground slots, not in place
    assert record.min_flown_separation() >= digits.limits.min_separation_m - 0.3
    assert record.tracking_error().max() < 0.5  # the way down is flown as planned
    assert [e.split(" ", 3)[2] for e in record.events] == ["pause:", "abort:"], record.events
    assert "certified" in record.events[1]


@pytest.mark.slow
def test_pause_resume_then_abort_keep_the_drones_on_certified_paths(digits):
    move = next(p for p in digits.phases if p.name == "to two")
    later = next(p for p in digits.phases if p.name == "to three")

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + move.start_s + 1.5)
        assert await fleet.pause()
        assert not await fleet.pause()
        stop = fleet.t0 + fleet.leg.start_s + fleet.leg.warp.ramps[-1].t1_s
        await asyncio.sleep(stop - time.monotonic() + 1.0)
        still = sim.dyn.pos.copy()
        await asyncio.sleep(2.0)
        moved_while_paused = float(np.abs(sim.dyn.pos - still).max())
        assert await fleet.resume()
        resumed_at = fleet.leg.warp.ramps[-1]
        # The rest of the show comes as late as the pause lasted; abort in the middle of a move.
        late = (resumed_at.t1_s - resumed_at.tau1_s) + fleet.leg.start_s
        await asyncio.sleep(fleet.t0 - time.monotonic() + later.start_s + late + 2.0)
        assert await fleet.abort_to_ground()
        await task
        await fleet.finish()
        return fleet.record, moved_while_paused

    (record, moved), sim = run(digits, body)
    assert moved < 0.1  # at rest while paused
    assert record.tracking_error().max() < 0.5  # stopping, resuming and the way down flown as planned
    assert record.min_flown_separation() >= digits.limits.min_separation_m - 0.3
    assert not sim.dyn.armed.any() and _ground_spacing(sim) >= digits.limits.min_separation_m - 0.3
    assert [e.split(" ", 3)[2] for e in record.events] == ["pause:", "resume:", "pause:", "abort:"], record.events


@pytest.mark.slow
def test_a_gcs_started_again_brings_the_held_drones_down_on_a_certified_way(digits):
    """The GCS dies during the '1': PX4's offboard-loss failsafe (Hold, set at preflight) keeps
    the drones in the air where they stopped; a new GCS attaches and lands them apart."""
    hold = next(p for p in digits.phases if p.name == "one")
    sim, urls = fleet_for_show(digits)
    sim.start()

    async def first_gcs():
        fleet = Fleet(digits, urls)
        try:
            await fleet.connect()
            await fleet.preflight()
            await fleet.start()
            task = asyncio.create_task(fleet.stream())
            await asyncio.sleep(fleet.t0 - time.monotonic() + hold.start_s + 0.5)
            fleet.abort()  # the GCS is gone: no setpoints, no landing
            await task
        finally:
            await fleet.close()

    async def second_gcs():
        await asyncio.sleep(4.0)  # PX4's failsafe acts after COM_OF_LOSS_T
        airborne_modes = {v.mode_name for v in sim.vehicles if sim.dyn.pos[v.index, 2] < -1.0}
        fleet = Fleet(digits, urls)
        try:
            await fleet.connect()
            assert await fleet.recover()
            await fleet.stream()
            await fleet.finish()
            return airborne_modes, fleet.record
        finally:
            await fleet.close()

    try:
        asyncio.run(first_gcs())
        modes, record = asyncio.run(second_gcs())
    finally:
        sim.stop()
    assert modes == {"HOLD"}
    assert len(record.slot_of_drone) == 16 and record.events[0].split(" ")[2] == "recover:"
    assert not sim.dyn.armed.any() and np.allclose(sim.dyn.pos[:, 2], 0.0, atol=0.05)
    assert _ground_spacing(sim) >= digits.limits.min_separation_m - 0.3
    assert record.min_flown_separation() >= digits.limits.min_separation_m - 0.3


@pytest.mark.slow
def test_a_stall_of_the_gcs_itself_is_an_alert_not_a_reason_to_take_drones_out(digits):
    """The GCS's loop stops for 1.5 s mid-transition (the machine is busy): the drones fall up to
    2 m behind a plan they got no setpoints for. That is this GCS's fault, not theirs: a warning
    says so and no drone is taken out (with bubbles judged again after 2 s, two were, and the
    show hung on them); once setpoints come again PX4 brings them back onto their plans."""

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 8.0)  # mid-transition to the '1', 2.5 m/s
        time.sleep(1.5)  # the whole loop stalls: no setpoints, no telemetry handled
        await asyncio.sleep(5.0)
        errors = dict(fleet.errors)
        assert await fleet.abort_to_ground()
        await task
        await fleet.finish()
        return fleet.record, errors

    (record, errors), sim = run(digits, body)
    stall = next(a for a in record.alerts if a.kind == "stream_stalled")
    assert stall.severity == "warning" and stall.sysid is None and 9.3 < stall.t_s < 9.8
    assert "no setpoints for 1.5" in stall.detail
    assert {a.kind for a in record.alerts} <= {"stream_stalled", "off_plan"}, record.alerts  # (2 m behind)
    assert max(errors.values()) < 0.5  # back on their plans 5 s after
    assert not sim.dyn.armed.any()


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["flyaway", "rtk_lost"])
def test_a_drone_flying_away_is_taken_out_by_its_bubble_before_it_nears_anyone(digits, fault):
    """Drone 5's offboard setpoints drift off at 1 m/s (a fly-away), or its GPS loses RTK (its
    position now known to 1.78 m, more than its bubble): outside its bubble for the grace it is
    taken out, PX4's Hold stops it and it comes straight down (or the show aborts clear of it; a
    way down its column blocks is planned again once it has landed). It never comes within the
    bubbles' hard clearance of a neighbour."""
    seen = {}

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 10.0)
        runaway = sim.vehicles[4]
        if fault == "flyaway":
            runaway.flyaway_mps, runaway.flyaway_t0 = np.array([0.0, 1.0, 0.0]), sim.now()
        else:
            with sim.lock:
                sim._inject(runaway, mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_WRONG, 0)
        cut = time.monotonic()
        while not any(a.kind == "bubble_left" for a in fleet.record.alerts) and time.monotonic() - cut < 15:
            await asyncio.sleep(0.05)
        seen["taken_out_after_s"] = time.monotonic() - cut
        await asyncio.sleep(1.0)
        seen["mode"] = runaway.mode_name
        await asyncio.sleep(8.0)
        fleet.abort()
        await task
        await fleet.land_all()
        await fleet._wait_disarmed()
        return fleet.record

    record, sim = run(digits, body)
    kinds = [(a.kind, a.sysid) for a in record.alerts]
    assert ("bubble_left", 5) in kinds, kinds
    bubble = next(a for a in record.alerts if a.kind == "bubble_left")
    assert "bubble; PX4 Hold" in bubble.detail and bubble.severity == "critical"
    if fault == "rtk_lost":  # seen at the next GPS report and status poll (1 Hz each)
        assert "its position known to 1.78 m" in bubble.detail
    assert seen["mode"] == "HOLD" and seen["taken_out_after_s"] < (2.0 if fault == "flyaway" else 3.0)
    flown = np.stack(record.flown_m)
    slot = record.slot_of_drone[5]
    others = [j for j in range(flown.shape[1]) if j != slot]
    gaps = np.linalg.norm(flown[:, others] - flown[:, [slot]], axis=2)
    airborne = flown[:, others, 2] > 0.5
    # Held, it brakes and stops: it is measured while held too, and the bubbles' promise holds (two
    # drones inside their bubbles stay HARD_CLEARANCE_M apart; this one left its bubble by at most
    # what it flew in the grace and braking).
    assert np.nanmin(np.where(airborne, gaps, np.inf)) >= HARD_CLEARANCE_M
    assert {s for _, s in kinds if s is not None} == {5}  # no other drone raised an alarm


@pytest.mark.slow
def test_a_gcs_workers_safety_layer_brings_every_workers_drones_down_on_one_way(digits):
    """Two GCS workers. Drone 5 (the first worker's) loses RTK mid-show: taken out by its bubble,
    it can neither come straight down nor hover clear of its neighbours, so the show must abort.
    The worker cannot plan that (it knows only its own drones): it asks its coordinator, which
    brings every drone of both workers down on one certified way, clear of the held one."""

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 10.0)
        with sim.lock:
            sim._inject(sim.vehicles[4], mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_WRONG, 0)
        await asyncio.wait_for(task, 90)
        await fleet.land_all()
        await fleet.finish()
        return fleet.record

    record, sim = run(digits, body, workers=2)
    assert any((a.kind, a.sysid) == ("bubble_left", 5) for a in record.alerts), record.alerts
    assert any(a.kind == "abort_asked" for a in record.alerts), record.alerts
    down = next(e for e in record.events if "abort: way down for" in e)
    # Both workers' drones, clear of the held drone coming straight down.
    assert "way down for 15 drones" in down and "below 1 lost or descending drones" in down, record.events
    flown = np.stack(record.flown_m)
    others = [record.slot_of_drone[s] for s in record.slot_of_drone if s != 5]
    assert closest_airborne(flown[:, others]) >= 1.5
    assert not sim.dyn.armed.any()


@pytest.mark.slow
@pytest.mark.parametrize("layer", ["bubble", "predictive", "hard"])
def test_a_drone_flying_at_the_fence_is_stopped_inside_by_the_next_layer(digits, layer):
    """The layers act in their order: a drone flying at 3 m/s toward the fence is taken out by its
    bubble first and stopped inside; with the bubbles off, the predictive layer holds it before it
    crosses; with the GCS's layers off too, PX4's uploaded fence (GF_ACTION land) lands it at the
    boundary."""
    from planner.geofence import fence_clearance_m

    caught = {"bubble": "bubble_left", "predictive": "fence_predicted"}

    async def body(fleet, sim):
        await fleet.preflight()
        if layer != "bubble":
            fleet.bubbles.radius_m = 0.0  # the first layer off
        if layer == "hard":
            fleet.fence_watch = None
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 10.0)
        v = sim.vehicles[4]
        v.flyaway_mps, v.flyaway_t0 = np.array([0.0, 3.0, 0.0]), sim.now()
        cut = time.monotonic()
        while time.monotonic() - cut < 20 and not (
            any(a.kind == caught[layer] for a in fleet.record.alerts) if layer in caught else v.fence_breached
        ):
            await asyncio.sleep(0.05)
        await asyncio.sleep(4.0)
        mode = v.mode_name
        fleet.abort()
        await task
        await fleet.land_all()
        await fleet._wait_disarmed()
        return fleet.record, mode

    (record, mode), sim = run(digits, body)
    v = sim.vehicles[4]
    flown = np.stack(record.flown_m)[:, record.slot_of_drone[5]]
    from fleet.frames import ned_to_show

    truth = ned_to_show(
        np.array([row.pos_ned_m for row in v.log]), digits.frame.heading_deg
    )  # the simulator's own record
    worst = fence_clearance_m(truth, digits.geofence)
    if layer in caught:
        acted = [a.kind for a in record.alerts if a.sysid == 5 and a.kind in ("bubble_left", "fence_predicted")]
        # Held in PX4's Hold, or already coming straight down from there where its column is clear
        # (as under load, when the trip comes later in the show); PX4's fence never acted (below).
        assert acted[:1] == [caught[layer]] and mode in ("HOLD", "LAND"), (acted, record.events)
        assert not v.fence_breached and worst.min() > 0.0  # stopped inside: PX4's fence never acted
    else:
        assert v.fence_breached and mode == "LAND"
        assert worst.min() > -3.0  # caught at the boundary
    assert np.isfinite(flown).any()


def test_an_abort_with_nobody_left_on_the_plan_says_so_and_a_failed_safety_task_is_an_alert(digits):
    """Every drone held off its plan (say, all left their bubbles on a starved machine): there is
    no way down to plan, and the abort must say so rather than fail; and a task beside the stream
    that fails is an alert, never a silent "exception was never retrieved"."""

    async def body():
        fleet = Fleet(digits, [])
        fleet.clock.start_in(-10.0)
        assert not await fleet.abort_to_ground()

        async def broken():
            raise ValueError("no identity")

        fleet._spawn(broken())
        await asyncio.sleep(0.01)
        return fleet.record

    record = asyncio.run(body())
    assert any("no drone left on the plan" in e for e in record.events)
    assert [(a.kind, a.severity) for a in record.alerts] == [("task_failed", "critical")]
    assert "broken failed: ValueError('no identity')" in record.alerts[0].detail


@pytest.mark.slow
@pytest.mark.parametrize("workers", [None, 2])
def test_a_motor_failure_mid_hold_is_refilled_by_a_spare_and_the_formation_is_whole_again(digits, workers):
    """Two spares stand beside the grid. A motor fails in the first hold; the drone falls out of
    its bubble and is held (its column is clear: it comes down), the nearest spare is sent on a
    certified way in, joins the hole's path and takes its lights, and at the next hold every
    slot is flown again. With two GCS workers the failing drone is the first's (drones 1-9) and
    the spares the second's (10-18): chosen, planned and flown across them."""

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 13.0)  # the first hold: 12.7-14.7 s
        sim.dyn.motor_ok[0, 0] = False  # slot 1's drone, waiting dark at the staging layer
        await task
        await fleet.finish()
        return fleet.record

    record, sim = run(digits, body, workers=workers, spares=2)
    sent = [a for a in record.alerts if a.kind == "spare_sent"]
    joined = [a for a in record.alerts if a.kind == "spare_joined"]
    assert ("bubble_left", 1) in [(a.kind, a.sysid) for a in record.alerts], record.alerts
    assert len(sent) == 1 and [a.sysid for a in joined] == [sent[0].sysid] == [17], record.alerts  # the nearer
    assert joined[0].t_s - sent[0].t_s < 20.0
    # The formation is whole at the next hold: each slot's drone within 0.5 m of the plan there,
    # the spare (its own row in the record) on the hole's.
    t, planned, flown = np.asarray(record.t_s), np.stack(record.planned_m), np.stack(record.flown_m)
    i, spare = int(np.argmin(np.abs(t - 33.2))), record.slot_of_drone[17]
    rows = [*range(1, digits.drones), spare]
    assert spare == digits.drones
    assert np.linalg.norm(planned[i, rows] - flown[i, rows], axis=1).max() < 0.5
    assert np.linalg.norm(flown[i, spare] - digits.trajectory.evaluate(33.2)[0]) < 0.5
    # Its lights are the hole's from the join on (dark before).
    log = {round(r.t_s, 1): r.led_rgb for r in sim.vehicles[16].log}
    assert any(rgb != (0, 0, 0) for rgb in log.values())
    # Nobody came near anyone else in the air, the spare included (the falling drone apart).
    air = flown[:, 1:]
    assert closest_airborne(air) >= 1.5
    assert not sim.dyn.armed.any()


@pytest.mark.slow
@pytest.mark.parametrize("workers, fault_s", [(None, 21.5), (2, 21.5), (None, 10.0)])
def test_a_spare_waiting_aloft_takes_a_hole_within_20_s_of_the_take_out(digits, workers, fault_s):
    """With spares aloft, both spares take off with the show and wait dark behind it, at the
    formations' height (before, at the staging layer above their spots beside the grid: up to
    the show's width and height from a hole); a motor fails in the second hold (drone 5, in the
    '2'), and the nearer spare, armed and in OFFBOARD already, is on the hole's path within 20 s
    of the take-out and takes its lights. Nobody else comes within 1.5 m; every drone ends on the
    ground. With two GCS workers the spares wait aloft in the second (drones 10-18) and the hole
    is the first's. Failing at 10 s, while both spares still fly to their waiting spots (there
    at 14.1 and 16.0 s), the spare sets off from its way there as it moves."""

    async def body(fleet, sim):
        fleet.spares_aloft = True
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + fault_s)
        waiting = ned_to_show(sim.dyn.pos[16:18].copy(), digits.frame.heading_deg)
        sim.dyn.motor_ok[4, 0] = False
        await task
        await fleet.finish()
        return fleet.record, waiting

    (record, waiting), sim = run(digits, body, workers=workers, spares=2)
    if fault_s > 16.0:
        assert (waiting[:, 1] > digits.slots_m[:, 1].max() + digits.limits.min_separation_m).all(), waiting
        assert (waiting[:, 2] > digits.staging_lift_m + 5.0).all(), waiting
    assert any("spares 18, 17 wait aloft, dark, behind the show" in e for e in record.events), record.events
    out = next(a for a in record.alerts if (a.kind, a.sysid) == ("bubble_left", 5))
    sent = [a for a in record.alerts if a.kind == "spare_sent"]
    joined = [a for a in record.alerts if a.kind == "spare_joined"]
    assert len(joined) == 1 and joined[0].t_s - out.t_s < 20.0, record.alerts
    if fault_s < 14.0:  # sent on its way to wait aloft
        assert sent[0].t_s < 14.0, sent
    spare = joined[0].sysid
    lit = [(r.t_s, r.led_rgb) for r in sim.vehicles[spare - 1].log if r.led_rgb != (0, 0, 0)]
    assert lit, "the spare took the hole's lights"
    flown = np.stack(record.flown_m)
    row = record.slot_of_drone[5]  # (a merged record has every row in order)
    air = np.delete(flown, row if record.rows is None else record.rows.index(row), axis=1)
    assert closest_airborne(air) >= 1.5
    assert not sim.dyn.armed.any()


@pytest.mark.slow
def test_a_drone_whose_rtk_is_lost_flies_out_of_the_show_instead_of_aborting_it(digits):
    """Drone 9 loses RTK in the second transition: its position is known to 1.78 m only, so it
    leaves its bubble and is held, but it followed its setpoints. Hovering there it could not be
    kept clear of its neighbours' plans (before, the whole show aborted); instead it flies out
    of the show, back and down behind everyone, on a way that keeps that doubt from everyone's
    plan (or no nearer than they were), and the rest fly the show to its end."""

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 20.5)
        await fleet.inject_failure(9, "gps")
        await task
        await fleet.finish()
        return fleet.record

    record, sim = run(digits, body)
    out = next(a for a in record.alerts if (a.kind, a.sysid) == ("bubble_left", 9))
    assert "known to 1.78 m" in out.detail
    assert any("drone 9: held off its plan; flies out of the show" in e for e in record.events), record.events
    assert not any("abort" in e for e in record.events), record.events
    assert [a.sysid for a in record.alerts if a.kind in ("bubble_left", "left_offboard")] == [9], record.alerts
    # The truth (the simulator's), not the wandering estimate: drone 9 kept clear of everyone.
    truth = np.array([[row.pos_ned_m for row in v.log] for v in sim.vehicles])  # (one row per step for all)
    others = np.delete(truth, 8, axis=0)
    aloft = (truth[8, :, 2] < -0.5) & (others[:, :, 2] < -0.5)
    gaps = np.linalg.norm(others - truth[8], axis=2)[aloft]
    assert gaps.min() >= HARD_CLEARANCE_M, gaps.min()
    # It came down behind everyone, and the rest finished the show on their slots.
    end = ned_to_show(truth[8, -1], digits.frame.heading_deg)
    assert end[1] > digits.slots_m[:, 1].max() + digits.limits.min_separation_m
    assert not sim.dyn.armed.any()


@pytest.mark.slow
def test_the_operators_veto_keeps_a_hole_empty_and_calls_off_a_spare_still_on_the_ground(digits):
    """A motor fails in the first hold (injected as a test does on PX4 SITL: MAV_CMD_INJECT_FAILURE)
    and a spare is sent; the operator vetoes the swap before the
    spare sets off (``keep``): it is called off and lands where it stands, the hole stays empty,
    and a second failure is not refilled for that slot either."""

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 13.0)
        await fleet.inject_failure(1, "motor")  # through PX4's failure injection, as --event motor:1@13
        cut = time.monotonic()
        while not any(a.kind == "spare_sent" for a in fleet.record.alerts) and time.monotonic() - cut < 10:
            await asyncio.sleep(0.05)
        assert await fleet.keep_hole(1)
        roles = {s.sysid: s.role for s in fleet.snapshot()}
        await asyncio.sleep(6.0)
        spare = next(a.sysid for a in fleet.record.alerts if a.kind == "spare_sent")
        grounded = sim.dyn.pos[spare - 1, 2] > -0.3
        fleet.abort()
        await task
        await fleet.land_all()
        await fleet._wait_disarmed()
        return fleet.record, roles, spare, grounded

    (record, roles, spare, grounded), sim = run(digits, body, spares=2)
    assert roles[1] == "held" and roles[spare] == "spare", roles
    assert any(e.endswith(f"keep slot 1 empty: spare {spare} called off before it set off") for e in record.events)
    assert not any(a.kind == "spare_joined" for a in record.alerts) and grounded
    assert sum(a.kind == "spare_sent" for a in record.alerts) == 1  # not sent again for the vetoed slot


def test_a_battery_that_will_not_last_the_show_is_seen_from_its_own_use(digits):
    """90 % at the start, 70 % ten seconds in: 2 %/s is too much for the 42 s left with PX4's
    15 % reserve kept; a drone using a twentieth of that is fine."""
    from types import SimpleNamespace

    from fleet.session import Telemetry

    fleet = Fleet(digits, [])
    fleet.clock.start_in(0.0)
    thirsty = SimpleNamespace(sysid=1, telemetry=Telemetry(battery_pct=90.0))
    frugal = SimpleNamespace(sysid=2, telemetry=Telemetry(battery_pct=90.0))
    for s in (thirsty, frugal):
        assert fleet._battery_short(s, 2.0) == ""  # first seen
    thirsty.telemetry.battery_pct, frugal.telemetry.battery_pct = 70.0, 89.0
    assert fleet._battery_short(frugal, 12.0) == ""
    assert fleet._battery_short(thirsty, 8.0) == ""  # too soon to judge
    assert "needs" in fleet._battery_short(thirsty, 12.0)


@pytest.mark.slow
@pytest.mark.parametrize("workers", [None, 2])
def test_a_machine_too_slow_for_its_fleet_is_found_before_takeoff_and_nothing_flies(digits, monkeypatch, workers):
    """The stream's rate is measured while the drones spool up on their first setpoint; short of
    the floor (here made unreachable: ten times the asked rate), nothing takes off, everyone is
    disarmed where it stands, and the refusal says what was measured and what to change."""
    monkeypatch.setattr(stream_rate, "RATE_FLOOR", 10.0)

    async def body(fleet, sim):
        await fleet.preflight()
        with pytest.raises(StreamTooSlow) as info:
            await fleet.start()
        await asyncio.sleep(1.0)
        return str(info.value)

    message, sim = run(digits, body, workers=workers)
    assert "setpoints a second to each of its 16 drones before takeoff, of the 20 asked" in message
    assert "--workers" in message and "--rate" in message and "--time-scale" in message
    assert not sim.dyn.armed.any()
    assert max(-row.pos_ned_m[2] for v in sim.vehicles for row in v.log) < 0.1  # nothing left the ground


@pytest.mark.slow
def test_a_gcs_worker_that_dies_mid_show_is_an_alert_its_drones_hold_and_the_rest_fly_on(digits):
    """One of two GCS worker processes is killed 8 s into the show: the coordinator says which
    drones it held (PX4's offboard-loss failsafe holds them), the other worker's drones fly on; the
    show's return would pass through the held ones, so the rest come down on a way down clear of
    their columns, none nearer to one than it already was (before, the return flew through the
    held drones; then the rest hovered on the plan until the operator landed them in place)."""

    async def body(fleet, sim):
        await fleet.preflight()
        await fleet.start()
        task = asyncio.create_task(fleet.stream())
        await asyncio.sleep(fleet.t0 - time.monotonic() + 8.0)
        fleet.workers[0].proc.kill()
        await asyncio.wait_for(task, 90.0)
        return await fleet.finish()

    record, sim = run(digits, body, workers=2)
    lost = [a for a in record.alerts if a.kind == "worker_lost"]
    assert len(lost) == 1 and "drones 1 to 8" in lost[0].detail and lost[0].severity == "critical", record.alerts
    assert any("end: the show's return passes" in e for e in record.events), record.events
    assert any(
        "end: way down for 8 drones" in e and "clear of the columns below 8 lost or descending drones" in e
        for e in record.events
    ), record.events
    held = [v.mode_name for v in sim.vehicles[:8]]
    assert held == ["HOLD"] * 8, held  # PX4's offboard-loss failsafe
    # From the way down on, the others keep the separation from the held drones' columns, or
    # come no nearer than they stood (the flown way, to its tracking).
    begun = float(next(e for e in record.events if "end: way down" in e).split()[0][2:])
    columns = ned_to_show(sim.dyn.pos[:8], digits.frame.heading_deg)  # where they hover
    t, flown = np.asarray(record.t_s), np.stack(record.flown_m)[:, [record.slot_of_drone[s] for s in range(9, 17)]]
    near = np.array([[column_distance(p[None], columns) for p in row] for row in flown[t >= begun]])
    assert (near.min(axis=0) >= np.minimum(1.5, near[0]) - 0.1).all(), (near[0], near.min(axis=0))  # (tracking)
    assert not sim.dyn.armed[8:].any() and np.allclose(sim.dyn.pos[8:, 2], 0.0, atol=0.05)  # landed
