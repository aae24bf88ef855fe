"""Formations that turn or fly a path while they are shown: rigid, within the limits, certified, exportable."""

from __future__ import annotations

import numpy as np
import pytest

from planner import skybrush
from planner.errors import InputError
from planner.formation import FormationSpec, make_formation
from planner.kinematics import limits_report
from planner.limits import Limits
from planner.motion import Keyframe, Motion, keyframed_hold, pulsing_hold, sweeping_hold, turning_hold
from planner.placement import Placement
from planner.separation import certify
from planner.show import plan_show
from planner.spec import parse_spec
from planner.trajectory import Trajectory

LIMITS = Limits(min_separation_m=1.5)


@pytest.fixture(scope="module")
def ring():
    spec = FormationSpec("shape", "ring", count=60, placement=Placement(size_m=30.0, center_m=(0, 0, 25)))
    return make_formation(spec).points_m


@pytest.mark.parametrize("axis", ["z", "y"])
def test_a_turning_formation_keeps_its_spacing_and_the_limits(ring, axis):
    stage = turning_hold("ring", ring, 12.0, Motion(20.0, axis), LIMITS)
    traj = Trajectory((stage,))
    assert limits_report(traj).violations(LIMITS) == []
    ts = np.linspace(0.0, stage.duration_s, 12001)  # 1 kHz
    start = np.linalg.norm(ring[:, None] - ring[None], axis=2)
    worst = 0.0
    for t in ts[::37]:
        p = stage.evaluate(t)
        worst = max(worst, float(np.abs(np.linalg.norm(p[:, None] - p[None], axis=2) - start).max()))
    assert worst <= 2 * stage.deviation_m + 1e-9
    # It turns, and starts and ends at rest (the transitions around it are rest-to-rest lines);
    # Hermite pieces match position and velocity at their joins, acceleration to within 0.01 m/s^2.
    assert np.linalg.norm(stage.end_m - ring, axis=1).max() > 1.0
    for t in (0.0, stage.duration_s):
        assert np.abs(stage.evaluate(t, 1)).max() < 1e-9 and np.abs(stage.evaluate(t, 2)).max() < 0.01
    for t in stage.breaks_s[0, 1:-1]:
        jump = np.abs(stage.evaluate(t - 1e-9, 2) - stage.evaluate(t + 1e-9, 2)).max()
        assert jump < 0.01
    # The certificate agrees with brute force at 1 kHz: below it, and close.
    _certificate_agrees_with_sampling(traj, ts[::50])


def _certificate_agrees_with_sampling(traj: Trajectory, ts: np.ndarray) -> None:
    """The certified minimum distance is at most the closest pair sampled at ``ts``, within 5 mm."""
    report = certify(traj, LIMITS.min_separation_m)
    pairs = np.triu_indices(traj.drones, 1)
    sampled = min(np.linalg.norm(p[:, None] - p[None], axis=2)[pairs].min() for p in map(traj.evaluate, ts))
    assert report.min_distance_m <= sampled + 1e-9 and sampled - report.min_distance_m < 0.005


def test_the_turn_is_bounded_by_the_outermost_drones_speed(ring):
    fast = turning_hold("ring", ring, 12.0, Motion(360.0, "z"), LIMITS)  # asked far too fast
    assert limits_report(Trajectory((fast,))).violations(LIMITS) == []
    assert limits_report(Trajectory((fast,))).maxima()["max_speed_xy_mps"] > 0.8 * LIMITS.v_xy_mps


SPEC = """
[show]
name = "turning"
[fleet]
drones = 30
grid_spacing_m = 2.5
[[formation]]
name = "ring"
kind = "shape"
shape = "ring"
size_m = 24
center_m = [0, 0, 22]
hold_s = 8
[formation.motion]
rotate_deg_per_s = 15
axis = "y"
"""


def test_a_show_with_a_turning_formation_plans_certifies_and_exports(tmp_path):
    show = plan_show(parse_spec(SPEC, tmp_path / "turning.toml"))
    hold = next(p for p in show.phases if p.kind == "hold")
    assert show.kinematics.violations(show.limits) == [] and show.separation.ok
    a, b = show.trajectory.evaluate(hold.start_s + 0.01), show.trajectory.evaluate(hold.end_s - 0.01)
    assert np.linalg.norm(a - b, axis=1).max() > 1.0  # the ring turned during its hold
    back = skybrush.read_skyc(skybrush.write_skyc(show), "turning.skyc")
    assert back.kinematics.violations(show.limits) == []
    ts = np.linspace(0.0, show.duration_s, 500)
    assert np.abs(back.trajectory.sample(ts) - show.trajectory.sample(ts)).max() <= skybrush.SKYC_TOLERANCE_M


def test_a_motion_with_an_unknown_axis_is_refused_naming_the_field(tmp_path):
    with pytest.raises(InputError, match=r"motion.*axis"):
        parse_spec(SPEC.replace('axis = "y"', 'axis = "q"'), tmp_path / "turning.toml")
    with pytest.raises(InputError, match="rotate_deg_per_s"):
        parse_spec(SPEC.replace("rotate_deg_per_s = 15", "rotate_deg_per_s = 9000"), tmp_path / "turning.toml")


@pytest.mark.parametrize("hold_s,rate", [(0.0, 10.0), (5.0, 0.0)])
def test_a_turn_with_no_time_or_no_rate_is_a_plain_hold(ring, hold_s, rate):
    stage = turning_hold("ring", ring, hold_s, Motion(rate, "z"), LIMITS)
    assert stage.duration_s == hold_s and np.isfinite(stage.coeffs).all()
    assert np.allclose(stage.end_m, ring) and certify(Trajectory((stage,)), 1.5).min_distance_m > 1.5


PATH = ((12.0, 0.0, 4.0), (24.0, 6.0, 0.0))


def test_a_formation_flying_a_path_keeps_its_shape_the_limits_and_ends_at_rest_where_asked(ring):
    stage = sweeping_hold("ring", ring, 20.0, PATH, LIMITS)
    traj = Trajectory((stage,))
    assert limits_report(traj).violations(LIMITS) == []
    assert stage.duration_s == pytest.approx(20.0) and stage.keeps_vertical
    assert np.allclose(stage.end_m, ring + PATH[-1], atol=1e-6)  # the whole ring moved by the last waypoint
    ts = np.linspace(0.0, 20.0, 20001)  # 1 kHz
    start = ring[:, None] - ring[None]
    worst = max(
        float(np.linalg.norm((p[:, None] - p[None]) - start, axis=2).max()) for p in map(stage.evaluate, ts[::97])
    )
    assert worst <= 2 * stage.deviation_m + 1e-9 and stage.deviation_m < 0.001  # a translation: vectors kept
    for t in (0.0, 20.0):
        assert np.abs(stage.evaluate(t, 1)).max() < 1e-9
    centre = np.array([stage.evaluate(t).mean(axis=0) - ring.mean(axis=0) for t in ts[::10]])
    assert np.linalg.norm(centre - PATH[0], axis=1).min() < 0.05  # it passes through its waypoint
    _certificate_agrees_with_sampling(traj, ts[::250])


def test_a_path_longer_than_its_hold_is_refused_naming_the_fix(ring):
    with pytest.raises(InputError, match="more than its hold_s of 3 s; lengthen hold_s or shorten motion.path_m"):
        sweeping_hold("ring", ring, 3.0, PATH, LIMITS)


def test_a_show_whose_formation_flies_a_path_plans_certifies_and_the_next_move_starts_where_it_ended(tmp_path):
    text = SPEC.replace('rotate_deg_per_s = 15\naxis = "y"', "path_m = [[10, 0, 3], [20, 0, 0]]").replace(
        "hold_s = 8", "hold_s = 14"
    )
    show = plan_show(parse_spec(text, tmp_path / "path.toml"))
    hold = next(p for p in show.phases if p.kind == "hold")
    assert show.kinematics.violations(show.limits) == [] and show.separation.ok
    a, b = show.trajectory.evaluate(hold.start_s), show.trajectory.evaluate(hold.end_s)
    assert np.allclose(b - a, [20.0, 0.0, 0.0], atol=1e-6)
    after = show.trajectory.evaluate(hold.end_s + 0.05)
    assert np.linalg.norm(after - b, axis=1).max() < 0.05  # the way back starts from the moved ring
    back = skybrush.read_skyc(skybrush.write_skyc(show), "path.skyc")  # exports keep it within the limits
    assert back.kinematics.violations(show.limits) == []
    ts = np.linspace(0.0, show.duration_s, 500)
    assert np.abs(back.trajectory.sample(ts) - show.trajectory.sample(ts)).max() <= skybrush.SKYC_TOLERANCE_M
    for bad, match in (
        ("path_m = [[10, 0]]", "path_m: must be a list of lists of 3"),
        ("path_m = [[10, 0, 3]]\nrotate_deg_per_s = 10", "path_m: and rotate_deg_per_s are both given"),
    ):
        broken = SPEC.replace('rotate_deg_per_s = 15\naxis = "y"', bad)
        with pytest.raises(InputError, match=match):
            parse_spec(broken, tmp_path / "path.toml")


def test_a_light_wave_travels_along_the_formation_in_its_own_time_and_fades_in_and_out(tmp_path):
    text = SPEC.replace(
        '[formation.motion]\nrotate_deg_per_s = 15\naxis = "y"',
        '[formation.lights]\nwave_color = "#0000ff"\nwave_axis = "x"\nwavelength_m = 12\nperiod_s = 2',
    ).replace("hold_s = 8", 'hold_s = 8\ncolor = "#ff0000"')
    show = plan_show(parse_spec(text, tmp_path / "wave.toml"))
    hold = next(p for p in show.phases if p.kind == "hold")
    lit = show.lights.evaluate(hold.start_s).any(axis=1)
    for t in (hold.start_s, hold.end_s):  # the formation's own colour at both ends of the hold
        assert (show.lights.evaluate(t)[lit] == [255, 0, 0]).all()
    x = show.trajectory.evaluate(hold.start_s)[lit, 0]
    mid = show.lights.evaluate(hold.start_s + 4.0)[lit].astype(float)
    blue = mid[:, 2] / 255.0
    assert blue.max() > 0.9 and blue.min() < 0.1  # a full wave across the ring
    expected = (1 + np.cos(2 * np.pi * ((x - x.min()) / 12.0 - 4.0 / 2.0))) / 2
    assert np.abs(blue - expected).max() < 0.02  # along x, at the formation's own time
    later = show.lights.evaluate(hold.start_s + 4.5)[lit, 2] / 255.0
    assert np.abs(later - blue).max() > 0.3  # it travels
    with pytest.raises(InputError, match="wave_axis"):
        parse_spec(text.replace('wave_axis = "x"', 'wave_axis = "w"'), tmp_path / "wave.toml")


def test_a_beating_formation_only_grows_meets_the_limits_and_ends_where_it_started(ring):
    """A heart beat: the ring grows by 20 % about its centre and back, twice; no two drones come
    closer than the formation has them (so its certificate is the formation's own), the limits
    hold, the pieces join smoothly and it ends still, where it began."""
    stage = pulsing_hold("ring", ring, 16.0, Motion(pulse=0.2, pulses=2), LIMITS)
    traj = Trajectory((stage,))
    assert limits_report(traj).violations(LIMITS) == []
    start = np.linalg.norm(ring[:, None] - ring[None], axis=2)
    ts = np.linspace(0.0, stage.duration_s, 16001)  # 1 kHz
    centre = 0.5 * (ring.min(axis=0) + ring.max(axis=0))
    growth = []
    for t in ts[::41]:
        p = stage.evaluate(t)
        assert (np.linalg.norm(p[:, None] - p[None], axis=2) >= start - 1e-9).all()
        growth.append(np.linalg.norm(p - centre, axis=1).max() / np.linalg.norm(ring - centre, axis=1).max())
    assert max(growth) == pytest.approx(1.2, abs=1e-3) and sum(np.diff(np.sign(np.diff(growth))) < 0) == 2
    assert np.abs(stage.end_m - ring).max() < 1e-9
    for t in (0.0, stage.duration_s):
        assert np.abs(stage.evaluate(t, 1)).max() < 1e-9
    for t in stage.breaks_s[0, 1:-1]:
        for d in (0, 1, 2):
            assert np.abs(stage.evaluate(t - 1e-9, d) - stage.evaluate(t + 1e-9, d)).max() < 1e-5
    _certificate_agrees_with_sampling(traj, ts[::50])


def test_a_beat_too_big_for_its_hold_is_refused_naming_the_fix(ring):
    with pytest.raises(InputError, match="lengthen hold_s, or lower motion.pulse or motion.pulses"):
        pulsing_hold("ring", ring, 4.0, Motion(pulse=0.5, pulses=3), LIMITS)


def test_spares_waiting_at_the_staging_layer_stay_still_while_their_formation_beats(tmp_path):
    """30 drones, 24 in the ring: the six others wait dark at the staging layer and must not beat
    with it; the stage is then certified as general polynomials, in agreement with sampling."""
    spec = (
        SPEC.replace("size_m = 24", "size_m = 24\ndrones = 24")
        .replace("[0, 0, 22]", "[0, 0, 25]")
        .replace('rotate_deg_per_s = 15\naxis = "y"', "pulse = 0.15")
    )
    show = plan_show(parse_spec(spec, tmp_path / "beat.toml"))
    hold = next(p for p in show.phases if p.kind == "hold")
    a, b = show.trajectory.evaluate(hold.start_s), show.trajectory.evaluate((hold.start_s + hold.end_s) / 2)
    moved = np.linalg.norm(a - b, axis=1) > 0.5
    assert moved.sum() == 24 and np.allclose(a[~moved], b[~moved])
    assert show.separation.ok and show.kinematics.violations(show.limits) == []
    stage = show.trajectory.stages[list(show.phases).index(hold)]
    _certificate_agrees_with_sampling(Trajectory((stage,)), np.linspace(0.0, stage.duration_s, 400))


def test_two_motions_for_one_formation_are_refused_naming_both(tmp_path):
    with pytest.raises(InputError, match=r"rotate_deg_per_s: and pulse are both given.*keep one"):
        parse_spec(SPEC.replace('axis = "y"', "pulse = 0.2"), tmp_path / "turning.toml")


def _poses(ring, frames, axis="y"):
    from planner.motion import AXES, _rotated

    centre = 0.5 * (ring.min(axis=0) + ring.max(axis=0))
    return [
        centre + np.asarray(f.offset_m) + f.scale * _rotated(ring - centre, AXES[axis], np.radians(f.rotate_deg))
        for f in frames
    ]


def test_a_keyframed_formation_passes_each_pose_at_its_time_and_is_certified_as_flown(ring):
    """Grown and lifted, then turned and shrunk: every drone is at its place in each pose at the
    pose's time, at rest at the start and the end, within the limits, and the certificate of the
    pieces (general polynomials: a shrinking pose brings drones closer) agrees with 1 kHz sampling."""
    frames = (Keyframe(13.0, 1.3, 30.0, (0.0, 0.0, 3.0)), Keyframe(26.0, 0.8, 75.0))
    stage = keyframed_hold("ring", ring, 30.0, Motion(axis="y", keyframes=frames), LIMITS)
    traj = Trajectory((stage,))
    assert limits_report(traj).violations(LIMITS) == []
    for f, pose in zip(frames, _poses(ring, frames)):
        assert np.abs(stage.evaluate(f.t_s) - pose).max() < 1e-6
    assert (
        np.abs(stage.evaluate(0.0) - ring).max() < 1e-9 and np.abs(stage.end_m - _poses(ring, frames)[-1]).max() < 1e-6
    )
    for t in (0.0, 26.0, stage.duration_s):
        assert np.abs(stage.evaluate(t, 1)).max() < 1e-6
    start = np.linalg.norm(ring[:, None] - ring[None], axis=2)[np.triu_indices(len(ring), 1)].min()
    report = certify(traj, LIMITS.min_separation_m)
    assert report.min_distance_m < start  # the shrunk pose is closer than the ring: no rigid shortcut
    _certificate_agrees_with_sampling(traj, np.linspace(0.0, stage.duration_s, 30001)[::10])


def test_keyframes_too_fast_are_refused_with_the_time_they_need_and_that_time_is_enough(ring):
    frames = (Keyframe(3.0, 1.2, 20.0), Keyframe(6.0, 1.0, 40.0))
    with pytest.raises(InputError, match=r"give them about ([0-9.]+) times their t_s") as info:
        keyframed_hold("ring", ring, 40.0, Motion(axis="y", keyframes=frames), LIMITS)
    import re

    k = float(re.search(r"about ([0-9.]+) times", str(info.value)).group(1))
    slower = tuple(Keyframe(f.t_s * k * 1.02, f.scale, f.rotate_deg) for f in frames)
    stage = keyframed_hold("ring", ring, 40.0, Motion(axis="y", keyframes=slower), LIMITS)
    assert limits_report(Trajectory((stage,))).violations(LIMITS) == []


def test_keyframes_out_of_order_are_refused_naming_the_field(tmp_path):
    spec = SPEC.replace('rotate_deg_per_s = 15\naxis = "y"', "[[formation.motion.keyframes]]\nt_s = 9\n")
    with pytest.raises(InputError, match=r"formation\[1\]\.motion\.keyframes: must come in time order"):
        parse_spec(spec, tmp_path / "kf.toml")
    with pytest.raises(InputError, match=r"keyframes\[1\]\.scale: must be at least 0.1"):
        parse_spec(spec.replace("t_s = 9", "t_s = 4\nscale = 0"), tmp_path / "kf.toml")


def test_the_beat_and_pose_show_plans_certifies_and_keeps_its_motion_through_skyc():
    from conftest import SHOWS

    from planner.spec import load_spec

    show = plan_show(load_spec(SHOWS / "beat-and-pose.toml"))
    assert show.kinematics.violations(show.limits) == [] and show.separation.ok
    back = skybrush.read_skyc(skybrush.write_skyc(show), "beat.skyc")
    assert back.kinematics.violations(show.limits) == []
    ts = np.linspace(0.0, show.duration_s, 800)
    assert np.abs(back.trajectory.sample(ts) - show.trajectory.sample(ts)).max() <= skybrush.SKYC_TOLERANCE_M
