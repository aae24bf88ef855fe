"""Light channels: colours to actuator values and back, the stream's budget, the channel file,
and the light test through MAVSDK against simulated drones."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from conftest import SHOWS
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.lights import REFRESH_S, LightChannel, Lights, LightStream, load_lights, max_per_second
from fleet.protocol import ProtocolError, parse_request
from fleet.show_runner import Fleet
from fleet.simulated import fleet_for_show
from planner.errors import InputError
from planner.show import plan_show
from planner.spec import load_spec

levels = st.integers(0, 255)


@given(
    st.tuples(levels, levels, levels),
    st.floats(0.3, 4.0),
    st.floats(-1.0, -0.2),
    st.floats(0.2, 1.0),
    st.tuples(st.floats(900, 1200), st.floats(1800, 2100)),
)
def test_a_colour_sent_as_actuator_values_reads_back_from_px4s_outputs(rgb, gamma, off, full, pwm):
    """PX4 maps a value in [-1, 1] linearly onto [MIN, MAX] µs; undoing that and the channel's
    own mapping gives the colour back (outputs as floats: PX4 rounds to whole µs on top)."""
    channel = LightChannel(gamma=gamma, value_off=off, value_full=full)
    lo, hi = np.full(3, pwm[0]), np.full(3, pwm[1])
    values = channel.values(rgb)
    assert np.all((values >= min(off, full) - 1e-12) & (values <= max(off, full) + 1e-12))
    us = lo + (values + 1.0) / 2.0 * (hi - lo)
    assert np.allclose(channel.levels(us, lo, hi), rgb, atol=0.05)  # near black a gamma magnifies float rounding
    # At gamma 1 the whole-µs rounding of a 1000 µs range costs under half a level.
    linear = LightChannel()
    rounded = np.rint(1000 + (linear.values(rgb) + 1.0) / 2.0 * 1000)
    assert np.abs(linear.levels(rounded, np.full(3, 1000.0), np.full(3, 2000.0)) - rgb).max() <= 0.5


def test_the_actuator_command_sets_only_the_channels_sets():
    params = LightChannel(sets=(4, 2, 6)).command((255, 0, 51))
    assert params == [None, -1.0, None, 1.0, None, -0.6, 0.0]  # None is NaN on the wire: unchanged


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.0, 2.0), st.sampled_from(["step", "fade"])), min_size=1, max_size=8),
    st.floats(2.0, 20.0),
    st.floats(0.0, 0.02),
)
def test_no_drone_gets_more_than_its_budget_in_any_second_and_every_change_arrives(segments, budget, jitter):
    """Planned colours that step and fade at random, ticked at 20 Hz with jitter: at most
    ``budget`` commands in any one-second window, and the colour last sent ends up the plan's."""
    times, colour = [0.0], [0.0]
    for length, kind in segments:
        times.append(times[-1] + length)
        colour.append(np.random.default_rng(len(times)).uniform(0, 255) if kind == "step" else 255 - colour[-1])
        if kind == "step":
            times.insert(-1, times[-1])
            colour.insert(-1, colour[-2])

    def plan(t):
        return np.full((1, 3), np.interp(t, times, colour))

    stream = LightStream(1, budget)
    sent, t = [], 0.0
    rng = np.random.default_rng(0)
    h = 1.0 / budget
    while t < times[-1] + 2 * REFRESH_S:
        send, rgb = stream.due(t, np.array([0]), plan(t), plan(t + h / 2), plan(t + h))
        sent += [t] * len(send)
        t += 0.05 + rng.uniform(0, jitter)
    assert max_per_second(sent) <= int(budget)
    assert np.abs(stream.sent[0] - plan(times[-1])[0]).max() < 1.0


def test_a_lights_file_gives_the_wiring_and_per_drone_overrides(tmp_path):
    lights = load_lights(
        '[lights]\nchannel = "actuator"\ndriver = "PWM_AUX"\noutputs = [1, 2, 3]\ngamma = 2.2\n'
        '[lights.drone.7]\noutputs = [4, 5, 6]\n[lights.drone.1009]\nchannel = "led-control"\n',
        "lights.toml",
    )
    assert lights.channel(1).function_params() == [
        ("PWM_AUX_FUNC1", 301),
        ("PWM_AUX_FUNC2", 302),
        ("PWM_AUX_FUNC3", 303),
    ]
    assert lights.channel(7).outputs == (4, 5, 6) and lights.channel(7).gamma == 2.2  # the rest from [lights]
    assert lights.channel(1009).kind == "led-control"
    assert {lights.with_kind("none").channel(k).kind for k in (1, 7, 1009)} == {"none"}
    # configs/lights.toml documents exactly the built-in defaults.
    assert load_lights((SHOWS.parent / "lights.toml").read_text(), "configs/lights.toml") == Lights()


@pytest.mark.parametrize(
    "text, message",
    [
        ("[lights]\nsets = [1, 1, 2]\n", "lights.toml: lights.sets: [1, 1, 2] must be three different numbers"),
        ("[lights]\noutputs = [5, 6]\n", "lights.toml: lights.outputs: must be three whole numbers"),
        ('[lights]\nchannel = "dmx"\n', "lights.toml: lights.channel: 'dmx' is not known; use one of actuator"),
        ("[lights]\ngamma = 0\n", "lights.toml: lights.gamma: must be at least 0.2"),
        ("[lights]\nbrightness = 1\n", "lights.toml: lights.brightness: is not a known key"),
        ("[lights.drone.x]\n", "lights.toml: lights.drone.x: is not a drone number"),
        ("[lights.drone.1000]\n", "lights.toml: lights.drone.1000: is not a drone number"),
        ("[lights.drone.7]\ngama = 2\n", "lights.toml: lights.drone.7.gama: is not a known key"),
        ("[lights]\nvalue_off = 1.0\n", "lights.toml: lights.value_full: equals value_off"),
        ("[lights\n", "lights.toml: not valid TOML"),
    ],
)
def test_a_bad_lights_file_is_named_with_its_field_and_fix(text, message):
    with pytest.raises(InputError) as info:
        load_lights(text, "lights.toml")
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_the_light_test_command_takes_an_optional_list_of_system_ids():
    assert parse_request(b'{"cmd": "light_test"}')[2] == {}
    assert parse_request(b'{"cmd": "light_test", "args": {"sysids": [2, 5]}}')[2] == {"sysids": [2, 5]}
    with pytest.raises(ProtocolError, match="sysids must be a list of system ids"):
        parse_request(b'{"cmd": "light_test", "args": {"sysids": [2, "x"]}}')


@pytest.mark.slow
def test_the_light_test_cycles_the_colours_and_names_a_drone_whose_light_did_not_follow():
    show = plan_show(load_spec(SHOWS / "numbers.toml"))
    sim, urls = fleet_for_show(show)
    sim.start()

    async def main():
        fleet = Fleet(show, urls)
        try:
            await fleet.connect()
            await fleet.preflight()
            assert await fleet.light_test(step_s=0.6) == []
            lit = {row.led_rgb for row in sim.vehicles[0].log}
            assert {(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)} <= lit
            sim.vehicles[1].params["COM_PREARM_MODE"] = 0  # drone 2's outputs go dark on the ground
            problems = await fleet.light_test([2, 3], step_s=0.6)
            assert len(problems) == 1 and problems[0].startswith(
                "drone 2: light test: showed (0, 0, 0) for (255, 0, 0)"
            )
            with pytest.raises(InputError, match="no connected drone has system id 40"):
                await fleet.light_test([40])
            assert fleet.record.events[-1] == "light test: 2 drones, red green blue white off; 1 did not follow"
        finally:
            await fleet.close()

    try:
        asyncio.run(main())
    finally:
        sim.stop()
