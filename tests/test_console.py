"""The operator's console: its logic without a terminal, and the Textual app against a service."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import time

import pytest
from conftest import ROOT, SHOWS

from fleet.alerts import Alert
from fleet.client import FleetClient
from fleet.protocol import PhaseChange, Status
from fleet.service import FleetService
from fleet.show_runner import DroneState, Fleet
from gcs.console.app import ConsoleApp
from gcs.console.inventory import InventoryTable, cells
from gcs.console.model import ConsoleModel, parse_ids
from planner import showfile
from planner.show import plan_show
from planner.spec import load_spec


@pytest.fixture(scope="module")
def digits():
    return plan_show(load_spec(SHOWS / "numbers.toml"))


def _state(sysid, slot, link=0.1, battery=90.0, error=0.1, mode="OFFBOARD"):
    return DroneState(sysid, slot, (0.0, 0.0, 10.0), True, mode, battery, True, link, (255, 0, 0), error)


def test_ids_are_read_as_lists_and_ranges_and_bad_ones_say_how_to_write_them():
    assert parse_ids("5, 7-9 100-102") == {5, 7, 8, 9, 100, 101, 102}
    assert parse_ids("  ") is None
    for bad in ("a-3", "9-7", "5;6"):
        with pytest.raises(ValueError, match="e.g."):
            parse_ids(bad)


def test_problems_come_first_and_name_what_is_wrong():
    model = ConsoleModel()
    status = Status("flying", "Show", 6, 12.5, 60.0, 0, 1)
    model.update(
        status,
        [
            _state(1, 0),
            _state(2, 1, link=math.inf),
            _state(3, 2, battery=20.0),
            _state(4, 3, error=3.2),
            _state(5, 4, mode="HOLD"),
            _state(6, None),
        ],
    )
    assert [(r.sysid, r.problem) for r in model.rows] == [
        (2, "no link"),
        (3, "battery 20 %"),
        (4, "3.2 m off plan"),
        (5, "left OFFBOARD (HOLD)"),
        (1, ""),
        (6, ""),
    ]
    assert model.rows[-1].role == "out" and model.rows[-2].role == "slot 1"
    model.selection = parse_ids("1-3")
    assert [r.sysid for r in model.visible_rows()] == [2, 3, 1]
    assert model.clock_line().startswith("Show · flying · T+12.5/60 s")
    model.status = Status("flying", "Show", 6, 30.0, 60.0, 0, 1, motion="abort")
    assert model.clock_line().startswith("Show · ABORT · T+30.0/60 s")
    assert "drone 4" in model.question("kill", 4) and "falls" in model.question("kill", 4)


def test_the_inventory_shows_each_drones_network_and_system_id_beside_its_number():
    model = ConsoleModel()
    model.update(Status("flying", "Show", 2, 1.0, 60.0, 0, 1), [_state(7, 0), _state(1005, 1)])
    assert [cells(r)[:2] for r in model.rows] == [("7", "0:7"), ("1005", "1:5")]


def test_the_gps_column_shows_the_fix_and_how_far_off_a_drone_without_rtk_may_be():
    from dataclasses import replace

    model = ConsoleModel()
    rtk = replace(_state(1, 0), gps_fix="RTK fixed", position_uncertainty_m=0.03)
    plain = replace(_state(2, 1), gps_fix="3D fix", position_uncertainty_m=1.78)
    lost = replace(_state(3, 2), gps_ok=False, gps_fix="no fix")
    model.update(Status("flying", "Show", 3, 1.0, 60.0, 0, 1), [rtk, plain, lost])
    gps = {r.sysid: cells(r)[6] for r in model.rows}
    assert gps[1] == "RTK" and str(gps[2]) == "3D 1.8" and gps[2].style == "yellow"
    assert str(gps[3]) == "no" and gps[3].style == "bold red"


def test_alerts_replayed_on_re_attach_are_not_doubled_and_can_be_acknowledged():
    model = ConsoleModel()
    alert = Alert("link_lost", "no telemetry for 1.5 s", 10.0, 3)
    model.add_event(alert)
    model.add_event(alert)  # the subscription replays the alerts so far
    assert len(model.alerts) == 1 and model.unacknowledged() == 1
    assert model.acknowledge_all() == 1 and model.unacknowledged() == 0


def test_the_console_attaches_shows_refusals_asks_before_danger_and_re_attaches(digits, tmp_path):
    path = tmp_path / "control.sock"

    async def main():
        service = FleetService(Fleet(digits, []), digits, path)
        await service.open()
        app = ConsoleApp(path)
        async with app.run_test(size=(80, 24)) as pilot:
            await _until(lambda: app.model.attached)
            assert "waiting" in str(app.query_one("#timeline").render())
            await pilot.press("p")  # not flying: the service refuses and the console says why
            await _until(lambda: any("only while flying" in n.message for n in app._notifications))
            await pilot.press("a")
            assert app.screen.__class__.__name__ == "ConfirmScreen"  # abort asks first
            assert "descend to the ground slots" in str(app.screen.question)
            await pilot.press("n")
            await _until(lambda: any("abort: cancelled" in n.message for n in app._notifications))
            await pilot.press("slash", "3", "-", "5", "enter")
            assert app.model.selection == {3, 4, 5}
            await pilot.press("t")  # the light test of the selection needs a fleet ready to fly: refused, said why
            await _until(lambda: any("light test refused" in n.message for n in app._notifications))
            app.save_screenshot(str(tmp_path / "console_80x24.svg"))
            # The service goes away and comes back: the console attaches again by itself.
            await service.close()
            await _until(lambda: not app.model.attached)
            again = FleetService(Fleet(digits, []), digits, path)
            await again.open()
            t0 = time.monotonic()
            await _until(lambda: app.model.attached)
            assert time.monotonic() - t0 < 2.0
            await again.close()
        svg = (tmp_path / "console_80x24.svg").read_text()
        assert "Numbers" in svg and "waiting" in svg and "abort" in svg  # the line, the footer's keys

    asyncio.run(main())


async def _until(condition, timeout_s: float = 5.0) -> None:
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, "timed out"
        await asyncio.sleep(0.05)


@pytest.mark.slow
def test_an_operator_flies_pauses_lands_one_and_aborts_from_the_console(digits, tmp_path):
    """`dls fly --sim --wait` in its own process; the console starts it (confirmed), sees the
    drones move, pauses, resumes, lands one, aborts (confirmed); then closes mid-descent and the
    flight ends on its own. A script attached beside it dies mid-show without a goodbye: the
    setpoint stream does not notice."""
    show_path, out = tmp_path / "digits.dls", tmp_path / "fly"
    show_path.write_bytes(showfile.dumps(digits))
    sock = out / "control.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "fly", str(show_path), "--sim", "--wait", "-o", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )

    async def operator():
        app = ConsoleApp(sock)
        async with app.run_test(size=(160, 48)) as pilot:
            await _until(lambda: app.model.attached, 60)
            script = await FleetClient.open(sock)  # a second client, attached while the console is
            phases = []

            async def watch():
                async for event in script.events():
                    if isinstance(event, PhaseChange):
                        phases.append(event.phase)

            watching = asyncio.create_task(watch())
            await pilot.press("s", "y")
            await _until(lambda: app.model.status.phase == "flying", 60)
            assert {"preflight", "ready", "arming", "flying"} <= set(phases)
            rows, record = await script.snapshot(), await script.record()  # what a script reads
            assert len(rows) == 16 and {r.role for r in rows} == {"show"} and record.flying == 16
            assert record.alerts == () and record.t_s is not None and record.lost == ()
            watching.cancel()
            script._writer.transport.abort()  # the script dies mid-show
            await _until(lambda: app.model.status.t_s > 6.0, 30)
            heights = {r.sysid: r.pos_show_m[2] for r in app.model.rows}
            await asyncio.sleep(2.0)
            moved = {r.sysid: r.pos_show_m[2] - heights[r.sysid] for r in app.model.rows}
            await pilot.press("p")
            await _until(lambda: any("pause:" in n for n in app.model.notes), 10)
            await pilot.press("r")
            await _until(lambda: any("resume:" in n for n in app.model.notes), 10)
            table = app.query_one(InventoryTable)
            table.move_cursor(row=table._keys.index("7"))
            await pilot.press("l", "y")
            await _until(lambda: any("land 7:" in n for n in app.model.notes), 10)
            await pilot.press("a", "n")
            await asyncio.sleep(1.0)
            assert not any("abort:" in n for n in app.model.notes)  # not without a yes
            await pilot.press("a", "y")
            await _until(lambda: any("abort:" in n for n in app.model.notes), 10)
            app.save_screenshot(str(tmp_path / "console_160x48.svg"))
            return moved

    async def again():
        app = ConsoleApp(sock)
        async with app.run_test(size=(80, 24)):
            t0 = time.monotonic()
            await _until(lambda: app.model.attached and len(app.model.rows) == 16, 10)
            return time.monotonic() - t0

    try:
        moved = asyncio.run(operator())  # the console closes here, mid-descent
        attached_after = asyncio.run(again())  # and a new one shows the flight again
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    output = proc.stdout.read()
    assert proc.returncode == 0, output
    assert sum(dz > 0.5 for dz in moved.values()) >= 8  # the console saw the drones climb
    assert attached_after < 2.0
    report = json.loads((out / "flight.json").read_text())
    assert report["tracking_rms_m"]["max"] < 0.5 and report["min_flown_separation_m"] >= 1.5
    assert not [a for a in report.get("alerts", []) if a["severity"] == "critical"]
    assert report["setpoint_rate_hz"] >= 19.0 and report["setpoint_interval_p99_s"] < 0.1
    assert "slot 7" in (tmp_path / "console_160x48.svg").read_text() or "land 7" in output


def test_the_inventory_orders_by_what_the_operator_asks_with_problems_always_first():
    model = ConsoleModel()
    states = [_state(1, 0, error=0.2, battery=80.0), _state(2, 1, error=0.5), _state(3, 2, battery=20.0)]
    states += [_state(4, 3, error=0.1, battery=50.0)]
    model.update(Status("flying", "Show", 4, 5.0, 60.0, 0, 1), states)
    assert [r.sysid for r in model.rows] == [3, 1, 2, 4]  # the low battery first, then by id
    assert model.next_sort() == "error" and [r.sysid for r in model.rows] == [3, 2, 1, 4]
    assert model.next_sort() == "battery" and [r.sysid for r in model.rows] == [3, 4, 1, 2]
    model.update(Status("flying", "Show", 4, 5.5, 60.0, 0, 1), states)  # the order stays chosen
    assert [r.sysid for r in model.rows] == [3, 4, 1, 2]
