"""MAVLink networks: drone numbers, port ranges, and what connect says when drones are missing."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from conftest import SHOWS

from fleet.networks import DroneId, expand_urls, number_ranges, sim_ids
from fleet.ports import free_port_block, listen_urls
from fleet.shards import shard_links
from fleet.show_runner import LINKS_PER_MAVSDK, Fleet, PreflightError
from fleet.sim.px4 import SimFleet
from fleet.simulated import fleet_for_show
from planner.show import plan_show
from planner.spec import load_spec, parse_spec


def test_a_drone_is_named_by_one_number_that_keeps_its_network_and_id():
    assert DroneId(0, 7).number == 7 and str(DroneId(0, 7)) == "drone 7"
    assert DroneId(2, 5).number == 2005 and str(DroneId(2, 5)) == "drone 2005 (network 2, id 5)"
    assert DroneId.of(2005) == DroneId(2, 5)
    ids = sim_ids(450)
    assert ids[0] == DroneId(0, 1) and ids[199] == DroneId(0, 200) and ids[200] == DroneId(1, 1)
    assert number_ranges([d.number for d in ids]) == "1 to 200, 1001 to 1200, 2001 to 2050"


def test_port_ranges_are_written_out_and_bad_ones_refused():
    assert expand_urls(["udpin://0.0.0.0:14540-14542", "serial:///dev/ttyUSB0:57600"]) == [
        "udpin://0.0.0.0:14540",
        "udpin://0.0.0.0:14541",
        "udpin://0.0.0.0:14542",
        "serial:///dev/ttyUSB0:57600",
    ]
    for bad in ("udpin://0.0.0.0:14542-14540", "udpin://0.0.0.0:0-3", "udpin://0.0.0.0:60000-70000"):
        with pytest.raises(ValueError, match="the port range must go up"):
            expand_urls([bad])


def test_worker_processes_line_up_with_networks():
    urls = [f"u{k}" for k in range(300)]
    parts = shard_links(urls, [0] * 200 + [1] * 100)
    assert [(len(p), n) for p, n in parts] == [(50, 0)] * 4 + [(50, 1)] * 2
    assert [(len(p), n) for p, n in shard_links(urls[:16], [0] * 8 + [1] * 8, workers=2)] == [(8, 0), (8, 1)]
    assert [n for _, n in shard_links(urls[:12], [0] * 10 + [1] * 2, workers=2)] == [
        0,
        0,
        1,
    ]  # each network one at least


def _refusal(sim: SimFleet, urls: list[str], timeout_s: float, networks=None) -> str:
    """What connect refuses with, the simulated vehicles answering meanwhile."""
    show = plan_show(load_spec(SHOWS / "numbers.toml"))
    sim.start()

    async def main():
        fleet = Fleet(show, urls, networks=networks)
        try:
            with pytest.raises(PreflightError) as info:
                await fleet.connect(timeout_s=timeout_s)
            return str(info.value)
        finally:
            await fleet.close()

    try:
        return asyncio.run(main())
    finally:
        sim.stop()


@pytest.mark.slow  # each waits out its connect timeout
@pytest.mark.parametrize("links", [3, LINKS_PER_MAVSDK + 1])
def test_two_drones_with_one_id_on_a_network_are_refused_naming_both(links):
    """Within one MAVSDK instance (it takes them for one drone) and across two (each hears one)."""
    base = free_port_block(links)
    urls = listen_urls(base, links)
    sysids = [*range(1, links), links - 1]  # the last two share an id
    message = _refusal(SimFleet(links, remote_ports=[base + i for i in range(links)], sysids=sysids), urls, 3.0)
    assert message == (
        f"{urls[-2]} and {urls[-1]} both carry system id {links - 1}; give each drone of a network its own "
        "MAV_SYS_ID, or put them on different networks"
    )


@pytest.mark.slow
def test_a_silent_link_is_named():
    base = free_port_block(2)
    urls = listen_urls(base, 2)
    message = _refusal(SimFleet(1, remote_ports=[base]), urls, 2.0, networks=[3, 3])
    assert message == (
        f"network 3: only 1 of 2 drones answered within 2 s; nothing arrives on {urls[1]}; check that drone's "
        "power, link and port"
    )


#: Four drones up to a ring and down again: a short show for a slowed fleet.
RING = """
[show]
name = "slow ring"
[fleet]
drones = 4
grid_spacing_m = 3.0
[[formation]]
kind = "shape"
shape = "ring"
drones = 4
size_m = 8
center_m = [0.0, 0.0, 14.0]
hold_s = 1
"""


@pytest.mark.slow
def test_a_slowed_fleet_flies_its_show_on_setpoints_at_the_rate_of_show_time():
    """At time scale 0.5 each drone gets 20 setpoints a second of its own time: the stream, and
    nothing on top (MAVSDK's Offboard plugin would re-send every 50 ms of real time, doubling it)."""
    show = plan_show(parse_spec(RING, Path("ring.toml")))
    sim, urls = fleet_for_show(show, speed=0.5)
    sim.start()

    async def main():
        fleet = Fleet(show, urls, time_scale=0.5)
        try:
            await fleet.connect()
            return await fleet.fly()
        finally:
            await fleet.close()

    try:
        record = asyncio.run(main())
    finally:
        sim.stop()
    assert not record.alerts, record.alerts
    assert record.tracking_error().max() < 0.3
    assert record.min_flown_separation() >= 1.5
    for v in sim.vehicles:
        first, last = v.setpoints_span_s
        assert v.setpoints / (last - first) == pytest.approx(20.0, rel=0.15), v.sysid
    assert not sim.dyn.armed.any()


def test_worker_records_keep_only_their_own_rows_and_merge_into_the_whole_show():
    """A 1,588-drone show over 32 workers ran out of memory when each worker kept every slot's row
    at every tick; now each keeps its own columns, and the merge puts them in their rows,
    interpolated to the first record's ticks."""
    import numpy as np

    from fleet.show_runner import FlightRecord

    def record(t, rows):
        r = FlightRecord(list(t), rows=rows)
        for tk in t:
            pos = np.array([[row, tk, 10.0] for row in rows], dtype=float)
            r.planned_m.append(pos)
            r.flown_m.append(pos + 0.1)
        return r

    a = record([0.0, 0.05, 0.10, 0.15], [0, 2, 4])  # a worker's slots 0 and 2, and spare row 4
    b = record([0.025, 0.075, 0.125], [1, 3])
    assert a.planned_m[0].shape == (3, 3)  # its own drones only
    merged = FlightRecord.merge([a, b])
    planned, flown = np.stack(merged.planned_m), np.stack(merged.flown_m)
    assert planned.shape == (4, 5, 3) and merged.rows is None
    assert np.allclose(planned[:, [0, 2, 4], 0], [0, 2, 4])  # the first record's own, as taken
    assert np.allclose(planned[1:3, [1, 3], 1], [[0.05, 0.05], [0.10, 0.10]])  # the other's, interpolated
    assert np.isnan(planned[0, 1]).all() and np.isnan(planned[3, 3]).all()  # outside its ticks
    assert np.allclose(flown[1:3, [1, 3]] - planned[1:3, [1, 3]], 0.1)


def test_worker_records_events_merge_in_show_time():
    """Each worker's events (a drone held, a spare waiting aloft) reach the merged flight report
    in show time (the coordinator used to keep only its own); one without a time (preflight's)
    stays after the event before it."""
    from fleet.show_runner import FlightRecord

    a = FlightRecord(events=["preflight: drone 3 was in OFFBOARD; switched to HOLD so it can arm", "t=12.5 s b"])
    b = FlightRecord(events=["t=0.0 s spares 17, 18 wait aloft", "t=20.1 s d"])
    quiet = FlightRecord(events=["t=3.0 s c"])
    merged = FlightRecord.merge([a, b, quiet])
    assert merged.events == [a.events[0], b.events[0], "t=3.0 s c", "t=12.5 s b", "t=20.1 s d"]
