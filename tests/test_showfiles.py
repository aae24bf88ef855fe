"""Show files in and out: our format, Skybrush .skyc and CSV, QGroundControl fences, refusals."""

from __future__ import annotations

import base64
import io
import json
import zipfile

import numpy as np
import pytest
from conftest import SHARED, SHOWS
from hypothesis import given, settings
from hypothesis import strategies as st

from planner import qgc, showfile, skybrush
from planner.errors import InputError
from planner.geofence import Geofence, fence_violations
from planner.lightcode import decode, encode
from planner.show import plan_show
from planner.spec import load_spec

DEMO = SHARED / "data" / "skybrush" / "demo-20-drones.skyc"


@pytest.fixture(scope="module")
def letters():
    return plan_show(load_spec(SHOWS / "letters.toml"))


def times_of(show, n=400):
    return np.linspace(0.0, show.duration_s, n)


def test_our_show_file_round_trip(letters):
    back = showfile.loads(showfile.dumps(letters), "letters.dls")
    t = times_of(letters)
    assert np.array_equal(back.trajectory.sample(t), letters.trajectory.sample(t))
    assert all((back.lights.evaluate(x) == letters.lights.evaluate(x)).all() for x in t)
    assert back.separation.min_distance_m == pytest.approx(letters.separation.min_distance_m)
    assert back.geofence.max_altitude_m == letters.geofence.max_altitude_m
    assert [p.name for p in back.phases] == [p.name for p in letters.phases]


def test_skyc_round_trip_keeps_positions_within_tolerance_and_colours_exactly(letters):
    data = skybrush.write_skyc(letters)
    back = skybrush.read_skyc(data, "letters.skyc")
    t = times_of(letters, 1000)
    err = np.linalg.norm(back.trajectory.sample(t) - letters.trajectory.sample(t), axis=2).max()
    assert err <= skybrush.SKYC_TOLERANCE_M
    frames = np.arange(0, letters.duration_s, 0.02)
    for x in list(letters.lights.times_s) + list(frames[::7]):
        assert (back.lights.evaluate(x) == letters.lights.evaluate(x)).all(), x
    assert back.drones == letters.drones
    assert np.allclose(back.slots_m, letters.slots_m)
    assert back.frame.origin_lat_deg == pytest.approx(letters.frame.origin_lat_deg, abs=1e-7)


def test_exported_skyc_follows_the_format_rules(letters):
    with zipfile.ZipFile(io.BytesIO(skybrush.write_skyc(letters))) as z:
        doc = json.loads(z.read("show.json"))
    assert doc["version"] == 1 and len(doc["swarm"]["drones"]) == letters.drones
    for k, drone in enumerate(doc["swarm"]["drones"]):
        traj = drone["settings"]["trajectory"]
        skybrush.validate_trajectory(traj, f"drone {k}", lambda where, problem: AssertionError(f"{where}: {problem}"))
        times = [p[0] for p in traj["points"]]
        assert all(b > a for a, b in zip(times, times[1:]))
        assert traj["points"][0][2] == [] and all(len(p[2]) <= 2 for p in traj["points"])
    v = doc["settings"]["validation"]
    assert v["minDistance"] == letters.limits.min_separation_m and v["maxVelocityXY"] == letters.limits.v_xy_mps
    assert doc["settings"]["geofence"]["polygons"][0]["isInclusion"] is True


def test_csv_round_trip_at_the_samples(letters):
    data = skybrush.write_csv(letters, rate_hz=4.0)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        names = z.namelist()
        first = z.read(names[0]).decode().splitlines()
    assert len(names) == letters.drones and names[0] == "Drone 1.csv"
    assert first[0] == "Time [msec],x [m],y [m],z [m],Red,Green,Blue"
    back = skybrush.read_csv(data, "letters.zip")
    samples = np.arange(0.0, letters.duration_s, 0.25)
    err = np.linalg.norm(back.trajectory.sample(samples) - letters.trajectory.sample(samples), axis=2).max()
    assert err <= 0.0005 * np.sqrt(3) + 1e-9  # written to the millimetre
    for x in samples:
        assert (back.lights.evaluate(x) == letters.lights.evaluate(x)).all()


def test_skybrush_demo_imports_and_checks():
    show = skybrush.read_skyc(DEMO.read_bytes(), DEMO.name)
    assert show.drones == 20 and show.duration_s == pytest.approx(184.448, abs=1e-3)
    # drone_01's keypoints 1 -> 2 are a cubic Bezier (nwu): P0 = P1 = (7.5, 10, 0), P2 = (8.71, 9.99, 2.91),
    # P3 = (7.5, 10, 5), from t = 16.111 s to 19.611 s. Halfway: (P0 + 3 P1 + 3 P2 + P3) / 8.
    with zipfile.ZipFile(DEMO) as z:
        traj = json.loads(z.read("drones/drone_01/trajectory.json"))
    t0 = traj.get("takeoffTime", 0.0)
    assert [p[0] for p in traj["points"][1:3]] == [16.111, 19.611]
    mid_nwu = (np.array([7.5, 10, 0]) * 4 + 3 * np.array([8.71, 9.99, 2.91]) + np.array([7.5, 10, 5])) / 8
    expect = np.array([-mid_nwu[1], mid_nwu[0], mid_nwu[2]])  # our frame: x = -Y, y = X
    assert np.allclose(show.trajectory.evaluate(t0 + (16.111 + 19.611) / 2)[0], expect, atol=1e-9)
    assert np.allclose(show.trajectory.evaluate(t0 + 16.111)[0], [-10.0, 7.5, 0.0])
    assert np.allclose(show.trajectory.evaluate(t0 + 19.611)[0], [-10.0, 7.5, 5.0])
    # The certificate is a lower bound close to what fine sampling sees.
    i, j = show.separation.pair
    ts = np.linspace(show.separation.time_s - 0.5, show.separation.time_s + 0.5, 4001)
    sampled = min(np.linalg.norm(show.trajectory.evaluate(t)[i] - show.trajectory.evaluate(t)[j]) for t in ts)
    assert show.separation.min_distance_m <= sampled + 1e-9
    assert sampled - show.separation.min_distance_m < 0.02
    assert 3.5 < show.separation.min_distance_m < 4.0
    m = show.kinematics.maxima()
    assert 4.0 < m["max_speed_xy_mps"] < 5.0 and 1.5 < m["max_speed_z_mps"] < 2.5


def test_dls_check_on_the_imported_demo(run_cli, tmp_path):
    code, out, _ = run_cli("import", DEMO, "-o", tmp_path / "demo.dls")
    assert code == 0 and "20 drones" in out
    code, out, _ = run_cli("check", tmp_path / "demo.dls", "--json")
    report = json.loads(out)
    assert report["drones"] == 20
    assert 3.5 < report["min_separation_m"] < 4.0
    assert report["max_speed_xy_mps"] > 4.0
    # The show's own validation settings ask for 5 m, which it does not keep: exit 1.
    assert code == 1 and report["separation_limit_m"] == 5


def test_qgc_plan_round_trip(letters):
    plan = json.loads(qgc.write_plan(letters.geofence, letters.frame))
    assert plan["fileType"] == "Plan" and plan["geoFence"]["version"] == 2
    back = qgc.read_plan(json.dumps(plan).encode(), "fence.plan", letters.frame, 100.0)
    assert np.allclose(back.polygons[0], letters.geofence.polygons[0], atol=0.01)


def test_geofence_check_finds_a_show_leaving_it(letters):
    tight = Geofence((np.array([[-3.0, -3], [3, -3], [3, 3], [-3, 3]]),), (True,), 15.0)
    problems = fence_violations(letters.trajectory, tight)
    assert any("ceiling" in p for p in problems) and any("inclusion polygon 1" in p for p in problems)
    assert fence_violations(letters.trajectory, letters.geofence) == []


def test_light_bytecode_documented_example():
    times, colors = decode(base64.b64decode("DAAGAAgA/wAyBACA/wACMg0A"), until_s=4.0)
    at = dict()
    for t, c in zip(times, colors):
        at.setdefault(round(t, 3), []).append(tuple(c))
    assert at[0.0][0] == (0, 0, 0)
    assert (0, 255, 0) in at[1.0] and (0, 128, 255) in at[1.0]  # fade ends, step to blue
    assert at[2.0][-1] == (0, 0, 0)  # the loop starts again: black


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 200), st.booleans(), st.tuples(*[st.integers(0, 255)] * 3)), min_size=1, max_size=12
    )
)
def test_light_bytecode_round_trip(steps):
    times, colors = [0.0], [(0, 0, 0)]
    for frames, jump, rgb in steps:
        t = times[-1] + frames / 50
        if jump:
            times.append(t), colors.append(colors[-1])
        times.append(t), colors.append(rgb)
    times, colors = np.array(times), np.array(colors, dtype=np.uint8)
    t2, c2 = decode(encode(times, colors), until_s=times[-1] + 1)
    for x in (np.arange(37) + 0.5) * times[-1] / 37 + 0.0013:  # off the 20 ms grid, so never on a step
        for axis in range(3):
            expect = np.interp(x, times, colors[:, axis].astype(float))
            got = np.interp(x, t2, c2[:, axis].astype(float))
            assert abs(expect - got) <= 1.0


def _skyc(doc: dict, extra: dict | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("show.json", json.dumps(doc))
        for name, value in (extra or {}).items():
            z.writestr(name, json.dumps(value))
    return buf.getvalue()


def _drone(points):
    return {"type": "generic", "settings": {"home": [0, 0, 0], "trajectory": {"version": 1, "points": points}}}


GOOD = [[0, [0, 0, 0], []], [5, [0, 0, 10], []]]
BAD_SHOWS = {
    "corrupt zip": (b"PK\x03\x04 not a zip at all", "not a readable ZIP"),
    "missing ref": (
        _skyc(
            {
                "version": 1,
                "swarm": {"drones": [{"type": "generic", "settings": {"trajectory": {"$ref": "./drones/d1.json#"}}}]},
            }
        ),
        "drones/d1.json",
    ),
    "nan coordinate": (
        _skyc({"version": 1, "swarm": {"drones": [_drone([[0, [0, 0, 0], []], [5, [0, float("nan"), 10], []]])]}}),
        "points[1]",
    ),
    "time backwards": (
        _skyc(
            {"version": 1, "swarm": {"drones": [_drone([[0, [0, 0, 0], []], [5, [0, 0, 10], []], [4, [0, 0, 5], []]])]}}
        ),
        "points[2]",
    ),
    "unknown version": (_skyc({"version": 7, "swarm": {"drones": [_drone(GOOD)]}}), "version"),
    "empty swarm": (_skyc({"version": 1, "swarm": {"drones": []}}), "swarm.drones"),
    "three controls": (
        _skyc({"version": 1, "swarm": {"drones": [_drone([[0, [0, 0, 0], []], [5, [0, 0, 10], [[0, 0, 1]] * 3]])]}}),
        "more than two control points",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_SHOWS))
def test_bad_skyc_one_line_exit_2_nothing_written(run_cli, tmp_path, case):
    data, expect = BAD_SHOWS[case]
    (tmp_path / "bad.skyc").write_bytes(data)
    code, _, err = run_cli("import", tmp_path / "bad.skyc", "-o", tmp_path / "out.dls")
    assert code == 2
    assert err.count("\n") == 1 and "bad.skyc" in err and expect in err, err
    assert not (tmp_path / "out.dls").exists()


def test_ref_parts_are_resolved():
    doc = {
        "version": 1,
        "swarm": {"drones": [{"type": "generic", "settings": {"trajectory": {"$ref": "./drones/d1.json#"}}}]},
    }
    show = skybrush.read_skyc(_skyc(doc, {"drones/d1.json": {"version": 1, "points": GOOD}}), "x.skyc")
    assert np.allclose(show.trajectory.evaluate(5.0)[0], [0, 0, 10])


def test_our_file_refuses_newer_versions_and_damage(run_cli, tmp_path, letters):
    data = showfile.dumps(letters)
    src = zipfile.ZipFile(io.BytesIO(data))
    meta = json.loads(src.read("meta.json"))
    meta["version"] = 99
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name in src.namelist():
            z.writestr(name, json.dumps(meta) if name == "meta.json" else src.read(name))
    (tmp_path / "new.dls").write_bytes(buf.getvalue())
    code, _, err = run_cli("check", tmp_path / "new.dls")
    assert code == 2 and "version" in err and "99" in err
    (tmp_path / "cut.dls").write_bytes(data[: len(data) // 2])
    code, _, err = run_cli("check", tmp_path / "cut.dls")
    assert code == 2 and "cut.dls" in err and err.count("\n") == 1
    with pytest.raises(InputError, match="not a dls show file"):
        showfile.loads(_skyc({"version": 1}), "x.dls")


@pytest.mark.slow
def test_export_and_preview_commands(run_cli, tmp_path, letters):
    (tmp_path / "s.dls").write_bytes(showfile.dumps(letters))
    for fmt, name in (("skyc", "s.skyc"), ("skybrush-csv", "s.zip"), ("qgc-plan", "s.plan")):
        code, _, err = run_cli("export", tmp_path / "s.dls", "--format", fmt, "-o", tmp_path / name)
        assert code == 0, err
    # A CSV export has no location: its fence (latitude, longitude) needs the show placed first.
    fence = ("import", tmp_path / "s.zip", "--fence", tmp_path / "s.plan", "-o", tmp_path / "again.dls")
    code, _, err = run_cli(*fence)
    assert code == 2 and "--origin" in err and not (tmp_path / "again.dls").exists()
    code, _, _ = run_cli(*fence, "--origin", ",".join(map(str, letters.frame.origin)))
    assert code == 0
    again = showfile.loads((tmp_path / "again.dls").read_bytes(), "again.dls")
    assert np.allclose(again.geofence.polygons[0], letters.geofence.polygons[0], atol=0.01)
    code, out, _ = run_cli("preview", tmp_path / "s.dls", "-o", tmp_path / "pics")
    assert code == 0
    pngs = sorted(p.name for p in (tmp_path / "pics").glob("*.png"))
    assert pngs == ["formation-01-T.png", "formation-02-S.png", "formation-03-A.png", "formation-04-G.png", "show.png"]
    from PIL import Image

    with Image.open(tmp_path / "pics" / "show.gif") as gif:
        assert gif.n_frames > 50
