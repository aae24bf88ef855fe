"""The fleet service's control socket: scripts attach, watch and command; bad requests change nothing."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import stat

import numpy as np
import pytest
from conftest import SHOWS

from fleet.alerts import SEVERITY, Alert
from fleet.client import CommandError, FleetClient
from fleet.protocol import MAX_LINE_BYTES, Note, encode, event_message, event_of
from fleet.service import FleetService
from fleet.show_runner import Fleet
from planner.show import plan_show
from planner.spec import load_spec


@pytest.fixture(scope="module")
def digits():
    return plan_show(load_spec(SHOWS / "numbers.toml"))


async def _raw(path, *lines: bytes) -> list[dict]:
    """Send raw lines, return every reply line (the hello first)."""
    reader, writer = await asyncio.open_unix_connection(str(path), limit=2**24)
    out = [json.loads(await reader.readline())]
    for line in lines:
        writer.write(line)
        await writer.drain()
        reply = await asyncio.wait_for(reader.readline(), 5)
        if not reply:
            break
        out.append(json.loads(reply))
    writer.close()
    return out


def test_bad_requests_get_one_line_errors_and_the_service_keeps_answering(digits, tmp_path):
    path = tmp_path / "control.sock"

    async def main():
        service = FleetService(Fleet(digits, []), digits, path)
        await service.open()
        try:
            assert stat.S_IMODE(os.stat(path).st_mode) == 0o600  # only this user may command the fleet
            replies = await _raw(
                path,
                b"this is not json\n",
                b"[1, 2]\n",
                b'{"id": 1, "cmd": "fly_to_the_moon"}\n',
                b'{"id": 2, "cmd": "land"}\n',
                b'{"id": 3, "cmd": "land", "args": {"sysid": "three"}}\n',
                b'{"id": 4, "cmd": "land", "args": {"sysid": true}}\n',
                b'{"id": 5, "cmd": "land", "args": {"sysid": 3, "now": 1}}\n',
                b'{"id": 6, "cmd": "pause"}\n',
                b'{"id": 7, "cmd": "connect"}\n',
                b'{"id": {"x": 1}, "cmd": "status"}\n',
                b'{"id": 8, "cmd": "kill", "args": {"sysid": 3}}\n',
                b'{"id": 9, "cmd": "status"}\n',
            )
            hello, errors, last = replies[0], replies[1:-1], replies[-1]
            assert hello == {
                "event": "hello",
                "data": {"protocol": 1, "show": digits.name, "drones": 16, "phase": "waiting"},
            }
            assert [e["ok"] for e in errors] == [False] * 11
            text = [e["error"] for e in errors]
            assert text[0].startswith("not a JSON line") and "JSON object" in text[1]
            assert "unknown command 'fly_to_the_moon'" in text[2] and "missing argument 'sysid'" in text[3]
            assert "sysid must be int" in text[4] and "sysid must be int" in text[5] and "'now'" in text[6]
            assert "only while flying" in text[7] and "--wait" in text[8] and "id must be" in text[9]
            assert "kill drone 3 needs confirmation" in text[10]
            assert [e.get("id") for e in errors[2:9]] == [1, 2, 3, 4, 5, 6, 7]
            assert all("\n" not in t for t in text)
            assert last["ok"] and last["result"]["phase"] == "waiting" and last["result"]["drones"] == 16
            # A line past the limit is refused and that connection closed; the next client is served.
            huge = await _raw(path, b'{"cmd": "status", "pad": "' + b"x" * (2 * MAX_LINE_BYTES) + b'"}\n')
            assert not huge[1]["ok"] and "longer than" in huge[1]["error"]
            async with await FleetClient.open(path) as one, await FleetClient.open(path) as two:
                assert (await one.status()).clients == 2 and await two.snapshot() == []
                with pytest.raises(CommandError, match="no connected drone has system id 3"):
                    await two.land(3)
        finally:
            await service.close()
        assert not path.exists()

    asyncio.run(main())


def test_a_waiting_service_takes_its_phases_in_order_only(digits, tmp_path):
    path = tmp_path / "control.sock"

    async def main():
        service = FleetService(Fleet(digits, []), digits, path, wait=True)
        await service.open()
        try:
            async with await FleetClient.open(path) as client:
                with pytest.raises(CommandError, match="next is connect"):
                    await client.start()
                with pytest.raises(CommandError, match="next is connect"):
                    await client.preflight()
                with pytest.raises(
                    CommandError, match=r"light_test: after preflight, before the start \(the flight is waiting\)"
                ):
                    await client.light_test([1, 2])
                assert (await client.status()).phase == "waiting"
        finally:
            await service.close()

    asyncio.run(main())


def test_a_second_service_refuses_a_live_socket_and_a_stale_one_is_replaced(digits, tmp_path):
    path = tmp_path / "control.sock"
    stale = socket.socket(socket.AF_UNIX)
    stale.bind(str(path))
    stale.close()  # a socket file nobody listens on, as a crashed service leaves it

    async def main():
        first = FleetService(Fleet(digits, []), digits, path)
        await first.open()
        try:
            with pytest.raises(Exception, match="another fleet service is running there"):
                await FleetService(Fleet(digits, []), digits, path).open()
        finally:
            await first.close()

    asyncio.run(main())


@pytest.mark.parametrize("kind", sorted(SEVERITY))
def test_every_alert_kind_crosses_the_socket_as_the_same_value(kind):
    alert = Alert(kind, "what happened", 12.5, 7)
    assert event_of(json.loads(encode(event_message(alert)))) == alert


def test_a_script_reads_alerts_as_values_and_the_record_so_far(digits, tmp_path):
    """Alerts raised in the fleet reach a subscribed script as the same values (a console attaching
    later gets them replayed), and the record query gives every alert and command outcome so far."""
    path = tmp_path / "control.sock"

    async def main():
        fleet = Fleet(digits, [])
        service = FleetService(fleet, digits, path)
        await service.open()
        try:
            async with await FleetClient.open(path) as early:
                events = early.events()
                fleet.record.alerts.append(Alert("link_lost", "no telemetry for 1.2 s", 10.0, 4))
                seen = [await asyncio.wait_for(anext(events), 5)]  # subscribed after it: replayed
                fleet.record.events.append("t=11.0 s pause: holding on the plan")
                seen.append(await asyncio.wait_for(anext(events), 5))  # and what comes after, live
                assert seen == [Alert("link_lost", "no telemetry for 1.2 s", 10.0, 4), Note(seen[1].text)]
                assert seen[1].text == "t=11.0 s pause: holding on the plan"
                async with await FleetClient.open(path) as late:
                    replayed = await asyncio.wait_for(anext(late.events()), 5)
                    assert replayed == seen[0] and replayed.severity == "critical"
                    record = await late.record()
                    layers = await late.fences()
                assert record.alerts == (seen[0],) and record.events == ("t=11.0 s pause: holding on the plan",)
                assert record.t_s is None and record.lost == () and record.flying == 0
                assert layers.bubble_m == fleet.bubble_radius_m > 0 and layers.predictive_margin_m == 2.0
                assert layers.fence.max_altitude_m == digits.geofence.max_altitude_m
                assert np.allclose(layers.fence.polygons[0], digits.geofence.polygons[0])
        finally:
            await service.close()

    asyncio.run(main())


def test_the_status_names_the_shows_phase_now_and_what_comes_next(digits):
    fleet = Fleet(digits, [])
    service = FleetService(fleet, digits, None)
    assert service.status().stage == "" and service.status().next_in_s is None  # not started
    hold = next(p for p in digits.phases if p.kind == "hold")
    after = digits.phases[digits.phases.index(hold) + 1]
    fleet.clock.t0 = fleet.clock.now() - (hold.start_s + 1.0)  # one second into the first hold
    status = service.status()
    assert (status.stage, status.next_stage) == (hold.name, after.name)
    assert status.next_in_s == pytest.approx(hold.end_s - hold.start_s - 1.0, abs=0.2)
    fleet.clock.t0 = fleet.clock.now() + 2.0  # T-2 s
    assert service.status().next_stage == digits.phases[0].name and service.status().next_in_s == pytest.approx(
        2.0, abs=0.2
    )
