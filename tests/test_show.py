"""Whole shows: planned from the paper's specs, certified, limits respected everywhere, LEDs in step."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHOWS

from planner.errors import InputError, SeparationError
from planner.limits import Limits
from planner.show import plan_show
from planner.spec import load_spec, parse_spec
from planner.transition import plan_transition


@pytest.fixture(scope="module")
def letters():
    return plan_show(load_spec(SHOWS / "letters.toml"))


@pytest.mark.parametrize("name", ["numbers", "letters", "shapes", "butterfly", "worldcup"])
def test_paper_scenarios_plan_with_zero_violations(name):
    show = plan_show(load_spec(SHOWS / f"{name}.toml"))
    assert show.separation.ok
    assert show.separation.min_distance_m >= 1.5
    assert not show.kinematics.violations(show.limits)


def test_limits_hold_everywhere_between_samples(letters):
    traj, limits = letters.trajectory, letters.limits
    times = np.linspace(0, traj.duration_s, 3000)
    v = traj.sample(times, 1)
    a = traj.sample(times, 2)
    j = traj.sample(times, 3)
    slack = 1 + 1e-6
    assert np.linalg.norm(v[..., :2], axis=2).max() <= limits.v_xy_mps * slack
    assert np.abs(v[..., 2]).max() <= limits.v_z_mps * slack
    assert np.linalg.norm(a, axis=2).max() <= limits.a_mps2 * slack
    assert np.linalg.norm(j, axis=2).max() <= limits.j_mps3 * slack
    # The report, from the polynomials, bounds what samples see, and is reached.
    m = letters.kinematics.maxima()
    assert m["max_speed_xy_mps"] >= np.linalg.norm(v[..., :2], axis=2).max() - 1e-9
    assert m["max_accel_mps2"] == pytest.approx(np.linalg.norm(a, axis=2).max(), rel=0.02)


def test_motion_is_continuous_in_position_velocity_acceleration(letters):
    traj = letters.trajectory
    for b in traj.starts_s[1:-1]:
        for k in (0, 1, 2):
            before, after = traj.evaluate(b - 1e-7, k), traj.evaluate(b + 1e-7, k)
            assert np.abs(before - after).max() < 1e-4


def test_takeoff_from_slots_and_landing_on_slots(letters):
    traj = letters.trajectory
    start, end = traj.evaluate(0.0), traj.evaluate(traj.duration_s)
    assert np.allclose(start, letters.slots_m)
    assert np.allclose(end[:, 2], 0.0)
    # Landing positions are ground slots, one drone each.
    slot_keys = {tuple(np.round(p, 6)) for p in letters.slots_m}
    assert {tuple(np.round(p, 6)) for p in end} == slot_keys
    # The climb is vertical.
    climb = traj.stages[0]
    assert np.allclose(climb.delta_m[:, :2], 0) and (climb.delta_m[:, 2] > 0).all()


def test_lights_follow_formations_and_spares_stay_dark(letters):
    spec = load_spec(SHOWS / "letters.toml")
    holds = [p for p in letters.phases if p.kind == "hold"]
    assert [p.name for p in holds] == ["T", "S", "A", "G"]
    first = holds[0]  # T uses 12 of the 16 drones
    mid = 0.5 * (first.start_s + first.end_s)
    colors = letters.lights.evaluate(mid)
    lit = colors.max(axis=1) > 0
    assert lit.sum() == spec.steps[0].formation.count == 12
    assert (colors[lit] == spec.steps[0].formation.color_rgb).all()
    # Dark drones wait on the staging layer, lit ones are in the formation.
    pos = letters.trajectory.evaluate(mid)
    assert np.allclose(pos[~lit, 2], spec.fleet.takeoff_altitude_m)
    assert (pos[lit, 2] > spec.fleet.takeoff_altitude_m + 2).all()
    # Fades happen during transitions: halfway into S the T colour is mixing with the S colour.
    to_s = next(p for p in letters.phases if p.name == "to S")
    halfway = letters.lights.evaluate(0.5 * (to_s.start_s + to_s.end_s))
    assert not (halfway == spec.steps[1].formation.color_rgb).all(axis=1).all()
    assert (letters.lights.evaluate(0.0) == 0).all() and (letters.lights.evaluate(letters.duration_s) == 0).all()


def test_tight_transition_is_repaired_and_certified():
    """Formations spaced under sqrt(2) x separation: the direct move comes too close, the repair fixes it."""
    limits = Limits()
    # Two offset square lattices at 1.6 m, the second rotated 45 degrees: CAPT alone guarantees only 1.13 m.
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6)), -1).reshape(-1, 2) * 1.6
    a = np.column_stack([g[:, 0], np.zeros(36), g[:, 1] + 20])
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    r = (g - g.mean(0)) @ np.array([[c, -s], [s, c]]) + g.mean(0)
    b = np.column_stack([r[:, 0] + 0.3, np.zeros(36), r[:, 1] + 20.5])
    members = np.ones(36, dtype=bool)
    plan = plan_transition("test", a, members, b, None, limits)
    assert plan.repaired, "the direct move was already safe: this test would prove nothing"
    assert plan.report.ok and plan.report.min_distance_m >= 1.5
    assert np.allclose(np.sort(plan.end_m, axis=0), np.sort(b, axis=0))


def test_unrepairable_transition_is_refused_with_the_pairs():
    limits = Limits()
    goals = np.array([[0.0, 0, 20], [3.0, 0, 20]])
    reserve = np.array([[0.0, 0, 20.5], [3.0, 0, 20.5]])  # reserve slots inside the formation
    start = np.array([[0.0, 0, 6], [3.0, 0, 6], [6.0, 0, 6]])
    with pytest.raises(SeparationError, match="test.*drones .* and .* at 0.50 m"):
        plan_transition("test", start, np.zeros(3, bool), goals, reserve, limits)


def test_formation_into_the_staging_layer_is_refused():
    text = (SHOWS / "numbers.toml").read_text().replace("size_m = 16", "size_m = 16\ncenter_m = [0, 0, 9]", 1)
    with pytest.raises(InputError, match="staging layer"):
        plan_show(parse_spec(text, SHOWS / "numbers.toml"))
