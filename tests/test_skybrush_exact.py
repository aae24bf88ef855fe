"""Skybrush files exactly: lights as the firmware plays them, keypoints within the limits after
rounding, on whole milliseconds, and round trips that keep what dls does not use."""

from __future__ import annotations

import base64
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner import keypoints, skybrush
from planner.kinematics import piece_maxima
from planner.lightcode import decode
from planner.limits import HEADROOM, Limits
from planner.show import plan_show
from planner.spec import load_spec
from planner.trajectory import PolyStage, Trajectory, as_poly

ROOT = Path(__file__).resolve().parent.parent
SHOWS = ROOT / "configs" / "shows"
DEMO = ROOT.parent / "shared" / "data" / "skybrush" / "demo-20-drones.skyc"

# --- lights: a light program player of our own, on the program's commands, not its bytes ---------

colour = st.tuples(*[st.integers(0, 255)] * 3)
frames = st.integers(0, 60)  # 0: a step, or two keyframes at the same time
command = st.one_of(
    st.tuples(st.just("set"), colour, frames),
    st.tuples(st.just("fade"), colour, frames),
    st.tuples(st.just("sleep"), st.just((0, 0, 0)), st.integers(1, 40)),
)
program = st.recursive(
    st.lists(command, min_size=1, max_size=6),
    lambda inner: st.lists(st.one_of(command, st.tuples(st.just("loop"), st.integers(1, 3), inner)), max_size=5),
    max_leaves=12,
)


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        out.append((n & 0x7F) | (0x80 if n > 0x7F else 0))
        n >>= 7
        if not n:
            return bytes(out)


def _bytes(ops) -> bytes:
    out = bytearray()
    for op in ops:
        if op[0] == "loop":
            out += bytes([0x0C, op[1]]) + _bytes(op[2]) + bytes([0x0D])
        elif op[0] == "set":
            out += bytes([0x04, *op[1]]) + _varint(op[2])
        elif op[0] == "fade":
            out += bytes([0x08, *op[1]]) + _varint(op[2])
        else:
            out += bytes([0x02]) + _varint(op[2])
    return bytes(out)


def _flat(ops):
    for op in ops:
        if op[0] == "loop":
            for _ in range(op[1]):
                yield from _flat(op[2])
        else:
            yield op


def _played(ops, t_s: float) -> np.ndarray:
    """The colour a drone shows at t_s: commands run one after another on the 50 fps clock, a set
    shows its colour from its start, a fade moves from the colour before it to its own."""
    now, shown = 0, np.zeros(3)
    for kind, rgb, n in _flat(ops):
        if now / 50 > t_s:
            break
        if kind == "set":
            shown = np.array(rgb, float)
        elif kind == "fade":
            if t_s < (now + n) / 50:
                w = (t_s - now / 50) / (n / 50)
                return (1 - w) * shown + w * np.array(rgb, float)
            shown = np.array(rgb, float)
        now += n
    return shown


@settings(max_examples=60, deadline=None)
@given(st.lists(program, min_size=1, max_size=4), st.lists(st.floats(0, 30), max_size=20))
def test_imported_lights_are_what_each_drones_program_plays(programs, extra_times):
    """Several drones' programs on one shared keyframe table: every drone, at every instant, shows
    what its own program plays (within the 1/255 of rounding), around steps and equal times too."""
    decoded = [decode(_bytes(p) + b"\x00", until_s=40.0) for p in programs]
    lights = skybrush._merge_lights(decoded, "test")
    probes = set(extra_times) | {round(k / 50, 2) for k in range(0, 40 * 50, 13)}
    for t, _ in decoded:
        probes |= set(t) | {x + 0.01 for x in t}
    for t in sorted(x for x in probes if x <= 40.0):  # decoded for the first 40 s
        got = lights.evaluate(t).astype(float)
        for d, ops in enumerate(programs):
            assert np.abs(got[d] - _played(ops, t)).max() <= 1.0, (d, t)


def test_light_programs_keep_wait_until_after_reset_clock_and_jumps():
    # Red for 1 s, reset the clock, wait until 0.5 s (counted from the reset), then green; jump over
    # a blue that would come next.
    red, green = bytes([0x04, 255, 0, 0]) + _varint(50), bytes([0x04, 0, 255, 0]) + _varint(0)
    head = red + bytes([0x0E, 0x03]) + _varint(25) + green
    jump_to = len(head) + 2 + 5
    prog = head + bytes([0x12]) + _varint(jump_to) + bytes([0x04, 0, 0, 255]) + _varint(0) + bytes([0x00])
    assert prog[jump_to] == 0x00
    t, c = decode(prog, until_s=5.0)
    lights = skybrush._merge_lights([(t, c)], "test")
    assert list(lights.evaluate(0.99)[0]) == [255, 0, 0]
    assert list(lights.evaluate(1.49)[0]) == [255, 0, 0]
    assert list(lights.evaluate(1.5)[0]) == [0, 255, 0] == list(lights.evaluate(4.0)[0])


# --- the real demo, round trip --------------------------------------------------------------------


def _sampled(show, dt=0.02):
    ts = np.arange(0.0, show.duration_s, dt)
    poly = as_poly(show.trajectory)
    n = show.drones
    pos = poly.at(np.repeat(np.arange(n), len(ts)), np.tile(ts, n)).reshape(n, len(ts), 3)
    colours = np.stack([show.lights.evaluate(t) for t in ts]).astype(int)
    return pos, colours


def test_the_demo_round_trips_within_a_millimetre_and_one_step_of_colour(run_cli, tmp_path):
    """import -> our show file -> export -> import: at 50 Hz the same positions within 1 mm and
    colours within 1/255, and each drone's lights as its own program in the original plays them."""
    code, _, _ = run_cli("import", DEMO, "-o", tmp_path / "demo.dls")
    assert code == 0
    code, _, _ = run_cli("export", tmp_path / "demo.dls", "--format", "skyc", "-o", tmp_path / "back.skyc")
    assert code == 0
    original = skybrush.read_skyc(DEMO.read_bytes(), DEMO.name)
    back = skybrush.read_skyc((tmp_path / "back.skyc").read_bytes(), "back.skyc")
    (p0, c0), (p1, c1) = _sampled(original), _sampled(back)
    assert np.abs(p1 - p0).max() <= 0.001
    assert np.abs(c1 - c0).max() <= 1
    with zipfile.ZipFile(DEMO) as z:
        for d in (0, 7, 19):
            data = json.loads(z.read(f"drones/drone_{d + 1:02d}/lights.json"))["data"]
            t, c = decode(base64.b64decode(data), until_s=back.duration_s)
            own = np.stack([skybrush._colour_at(t, c, np.array([x]), "right")[0] for x in np.arange(0, 180, 0.02)])
            assert np.abs(c1[: len(own), d] - own).max() <= 1, d


def test_a_round_trip_keeps_what_dls_does_not_use(tmp_path, run_cli):
    run_cli("import", DEMO, "-o", tmp_path / "demo.dls")
    run_cli("export", tmp_path / "demo.dls", "--format", "skyc", "-o", tmp_path / "back.skyc")
    with zipfile.ZipFile(DEMO) as z:
        src = json.loads(z.read("show.json"))
        cues = json.loads(z.read("cues.json"))
        first = json.loads(z.read("drones/drone_01/trajectory.json"))
    with zipfile.ZipFile(tmp_path / "back.skyc") as z:
        out = json.loads(z.read("show.json"))
    assert out["meta"] == src["meta"]  # id and title
    assert out["settings"]["cues"]["items"] == cues["items"]
    assert out["settings"]["validation"] == src["settings"]["validation"]  # maxAltitude too
    assert "geofence" not in out["settings"]  # none added
    assert out["environment"] == src["environment"]  # no location invented
    assert out["media"] == src["media"]
    names = [d["settings"]["name"] for d in out["swarm"]["drones"]]
    assert names == [d["settings"]["name"] for d in src["swarm"]["drones"]]
    t = out["swarm"]["drones"][0]["settings"]["trajectory"]
    assert (t["takeoffTime"], t["landingTime"]) == (first["takeoffTime"], first["landingTime"])
    assert out["swarm"]["drones"][0]["settings"]["landAt"] == src["swarm"]["drones"][0]["settings"]["landAt"]
    phases = skybrush.read_skyc((tmp_path / "back.skyc").read_bytes(), "back.skyc").phases
    assert [p.name for p in phases] == [c["name"] for c in cues["items"]]


def test_a_show_without_a_location_must_be_placed_to_fly(run_cli, tmp_path):
    run_cli("import", DEMO, "-o", tmp_path / "demo.dls")
    code, _, err = run_cli("fly", tmp_path / "demo.dls", "--sim", "-o", tmp_path / "out")
    assert code == 2 and "no location on Earth" in err and "--origin LAT,LON,ALT --heading DEG" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()
    code, _, _ = run_cli(
        "export", tmp_path / "demo.dls", "--format", "qgc-plan", "-o", tmp_path / "f.plan", "--origin", "47.4,8.5,500"
    )
    assert code == 0
    plan = json.loads((tmp_path / "f.plan").read_text())
    assert plan["mission"]["plannedHomePosition"][:2] == [47.4, 8.5]


# --- exports within the limits ---------------------------------------------------------------------


@pytest.fixture(scope="module", params=["numbers", "letters", "shapes", "butterfly"])
def planned(request):
    return plan_show(load_spec(SHOWS / f"{request.param}.toml"))


def test_exported_files_meet_the_limits_on_whole_milliseconds(planned):
    data = skybrush.write_skyc(planned)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        doc = json.loads(z.read("show.json"))
    times = np.array([p[0] for d in doc["swarm"]["drones"] for p in d["settings"]["trajectory"]["points"]])
    assert np.abs(times * 1000 - np.rint(times * 1000)).max() < 1e-6
    back = skybrush.read_skyc(data, "x.skyc")
    assert back.kinematics.violations(planned.limits) == []  # the exact extrema of what was written
    (p0, c0), (p1, c1) = _sampled(planned), _sampled(back)
    m = min(p0.shape[1], p1.shape[1])
    assert np.abs(p1[:, :m] - p0[:, :m]).max() <= skybrush.SKYC_TOLERANCE_M
    assert np.abs(c1[:m] - c0[:m]).max() == 0
    dv, da = keypoints.join_breaks(keypoints.fit(planned.trajectory, planned.limits))
    assert dv.max() <= keypoints.JOIN_DV_MPS and da.max() <= keypoints.JOIN_DA_MPS2
    # Written again, nothing moves.
    assert np.abs(_sampled(skybrush.read_skyc(skybrush.write_skyc(back), "y.skyc"))[0] - p1).max() < 1e-9


def test_firmware_takeoff_and_landing_agree_with_the_file(planned):
    data = skybrush.write_skyc(planned)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        drones = json.loads(z.read("show.json"))["swarm"]["drones"]
    keys = keypoints.fit(planned.trajectory, planned.limits)
    takeoff = skybrush.firmware_takeoff_s(keys)
    assert (takeoff >= 0).all()  # nobody has to leave before the show starts
    assert all(d["settings"]["trajectory"]["takeoffTime"] == 0 for d in drones)
    landing = np.array([d["settings"]["trajectory"]["landingTime"] for d in drones])
    assert np.abs(landing - skybrush.firmware_landing_s(keys)).max() <= 0.0005
    # libskybrush lands from 2.5 m above where the final descent ends.
    ends = planned.trajectory.evaluate(planned.duration_s)[:, 2]
    at_landing = np.array([planned.trajectory.evaluate(t)[i, 2] for i, t in enumerate(landing)])
    assert np.allclose(at_landing - ends, skybrush.FIRMWARE_PREFERRED_DESCENT_M, atol=0.01)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_keypoints_of_any_cubics_stay_within_what_they_reach(seed):
    """Random per-drone cubics with breaks off the millisecond grid, some pieces very short: the
    written keypoints are within 1 mm of them and reach no higher speed, acceleration or jerk than
    the limits or the cubics themselves do (with the planner's headroom for the refit)."""
    rng = np.random.default_rng(seed)
    n, k = 3, 6
    durations = rng.choice([0.0004, 0.003, 0.05, 0.7, 2.3], size=(n, k)) + rng.uniform(0, 1e-3, (n, k))
    breaks = np.concatenate([np.zeros((n, 1)), np.cumsum(durations, axis=1)], axis=1)
    breaks[:, -1] = breaks[:, -1].max()  # every drone's last cubic runs to the stage's end
    coeffs = rng.normal(0, [[5.0], [1.0], [0.3], [0.1]], size=(n, k, 4, 3))
    # Continuous to acceleration, as a planner's pieces are (a corner or a jump in acceleration at
    # a time off the millisecond grid cannot be written where it is).
    for p in range(1, k):
        T = durations[:, p - 1, None]
        c = coeffs[:, p - 1]
        coeffs[:, p, 0] = c[:, 0] + T * (c[:, 1] + T * (c[:, 2] + T * c[:, 3]))
        coeffs[:, p, 1] = c[:, 1] + T * (2 * c[:, 2] + 3 * T * c[:, 3])
        coeffs[:, p, 2] = c[:, 2] + 3 * T * c[:, 3]
    traj = Trajectory((PolyStage("random", breaks, coeffs),))
    limits = Limits(v_xy_mps=8.0, v_z_mps=4.0, a_mps2=5.0, j_mps3=10.0)
    keys = keypoints.fit(traj, limits)
    written = keys.stage()
    ts = np.linspace(0, min(keys.t_s[:, -1].min(), traj.duration_s), 2000)  # the file ends on the millisecond
    drones = np.repeat(np.arange(n), len(ts))
    exact = as_poly(traj)
    assert np.abs(written.at(drones, np.tile(ts, n)) - exact.at(drones, np.tile(ts, n))).max() < 0.001
    own = [x.max(axis=1) for x in piece_maxima(exact)]
    got = [x.max(axis=1) for x in piece_maxima(written)]
    for mine, theirs, cap in zip(got, own, (limits.v_xy_mps, limits.v_z_mps, limits.a_mps2, limits.j_mps3)):
        assert (mine <= np.maximum(cap, theirs / (1 - HEADROOM)) * (1 + 1e-6)).all()


def test_long_holds_are_cut_to_what_the_binary_format_holds():
    from planner.timing import line_profile
    from planner.trajectory import HoldStage, LineStage

    limits = Limits()
    ground = np.array([[0.0, 0, 0], [3, 0, 0]])
    up = ground + [0, 0, 10]
    traj = Trajectory(
        (
            LineStage("up", ground, up - ground, line_profile(up - ground, limits)),
            HoldStage("hold", up, 150.0),
            LineStage("down", up, ground - up, line_profile(ground - up, limits)),
        )
    )
    keys = keypoints.fit(traj, limits)
    assert np.diff(keys.t_s, axis=1).max() * 1000 <= keypoints.MAX_SEGMENT_MS
    ts = np.linspace(0, traj.duration_s, 3000)
    drones = np.repeat([0, 1], len(ts))
    exact = as_poly(traj).at(drones, np.tile(ts, 2))
    assert np.abs(keys.stage().at(drones, np.tile(ts, 2)) - exact).max() <= 0.001


@pytest.mark.parametrize(
    "kept",
    [5, {"drones": [1] * 16, "show": []}, {"drones": [{"settings": {"trajectory": {"takeoffTime": "x"}}}] * 16}],
)
def test_a_damaged_kept_source_is_ignored_not_written_half(kept):
    """A show file's ``source`` comes from disk: what does not fit is left out of the export."""
    from dataclasses import replace

    show = plan_show(load_spec(SHOWS / "numbers.toml"))
    back = skybrush.read_skyc(skybrush.write_skyc(replace(show, source={"skybrush": kept})), "b.skyc")
    assert back.drones == show.drones and back.kinematics.violations(show.limits) == []
