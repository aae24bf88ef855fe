"""The console's map, geofence view and main screens: geometry by property, screens by snapshot.

The screens are compared as text, read from Textual's own SVG screenshots (what the operator
sees, character for character). After a deliberate change of a screen, write the new snapshots
with ``DLS_SNAPSHOTS=update pytest tests/test_console_views.py`` and look at them.
"""

from __future__ import annotations

import asyncio
import html
import math
import os
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import SHOWS
from hypothesis import given
from hypothesis import strategies as st

from fleet.alerts import Alert
from fleet.protocol import FenceLayers, Note, Status
from fleet.show_runner import DroneState
from gcs.console.app import ConsoleApp
from gcs.console.canvas import BRAILLE_BASE, Canvas, Window
from gcs.console.fences import layer_lines
from gcs.console.map import MapState, MapView, draw
from gcs.console.model import ConsoleModel
from planner.geofence import Geofence
from planner.show import plan_show
from planner.spec import load_spec

SNAPSHOTS = Path(__file__).parent / "snapshots"
FENCE = Geofence((np.array([[-30.0, -10.0], [30.0, -10.0], [30.0, 30.0], [-30.0, 30.0]]),), (True,), 40.0)


@given(st.floats(-50, 50, allow_nan=False), st.floats(-50, 50, allow_nan=False), st.floats(0.05, 5.0, allow_nan=False))
def test_a_point_inside_the_window_lights_exactly_one_dot_where_it_is(x, y, m_per_dot):
    width, height = 40, 10
    window = Window((0.0, 0.0), m_per_dot)
    canvas = Canvas(width, height, window)
    drawn = canvas.points(np.array([[x, y]]), "", 1)
    col, row = math.floor(x / m_per_dot + width), math.floor(-y / m_per_dot + 2 * height)
    inside = 0 <= col < 2 * width and 0 <= row < 4 * height
    assert drawn == int(inside)
    lit = [(r, c) for r, line in enumerate(canvas.lines()) for c, ch in enumerate(line) if ch != " "]
    if inside:
        assert lit == [(row // 4, col // 2)]
        assert bin(ord(canvas.lines()[row // 4][col // 2]) - BRAILLE_BASE).count("1") == 1
    else:
        assert lit == []


def test_a_fitted_window_holds_every_point_and_zoom_and_pan_move_it():
    pts = np.array([[-20.0, 0.0], [20.0, 5.0], [0.0, 30.0]])
    window = Window.fit(pts, 80, 13)
    assert Canvas(80, 13, window).points(pts, "", 1) == 3
    assert Canvas(80, 13, window.zoomed(8.0)).points(pts, "", 1) == 0  # all three outside at x8
    right = window.zoomed(8.0).panned(window.zoomed(8.0).m_per_dot and 0.0, 0.0)
    assert right.centre_m == window.centre_m
    moved = window.panned(10.0, 0.0)
    assert moved.centre_m[0] == pytest.approx(window.centre_m[0] + 10 * window.m_per_dot)


def _row_state(sysid, slot, pos, planned, role="show", error=0.1, vel=(0.0, 0.0, 0.0), link=0.1):
    return DroneState(sysid, slot, pos, True, "OFFBOARD", 80.0, True, link, (255, 120, 0), error, role, planned, vel)


@pytest.fixture(scope="module")
def digits():
    return plan_show(load_spec(SHOWS / "numbers.toml"))


def _model(show) -> ConsoleModel:
    """16 drones of a show in the air at t = 12 s, one lost, one held, one far off; two spares."""
    planned = show.trajectory.evaluate(12.0)
    states = []
    for k, p in enumerate(planned):
        pos = tuple((p + [0.05, -0.05, 0.02]).tolist())
        role, error = "show", 0.07
        if k == 2:
            role = "lost"
        elif k == 4:
            role, pos = "held", tuple((p + [1.5, 0.0, 0.0]).tolist())
        elif k == 6:
            error, pos = 0.5, tuple((p + [0.5, 0.0, 0.0]).tolist())
        states.append(_row_state(k + 1, k, pos, tuple(p.tolist()), role, error, vel=(2.0, 0.0, 0.0)))
    states += [_row_state(17 + n, None, (-6.0 - 2 * n, -4.0, 0.0), (math.nan,) * 3, "spare") for n in range(2)]
    model = ConsoleModel(layers=FenceLayers(0.6, 2.0, 4.0, 0.3, FENCE))
    now = next(k for k, p in enumerate(show.phases) if p.start_s <= 12.0 < p.end_s)
    stage, after = show.phases[now], show.phases[now + 1]
    status = Status("flying", show.name, 16, 12.0, float(show.duration_s), 2, 1, "show", stage.name, after.name)
    model.update(replace(status, next_in_s=round(stage.end_s - 12.0, 1)), states)
    model.add_event(Alert("link_lost", "no telemetry for 1.6 s", 11.2, 3))
    model.add_event(Alert("bubble_left", "0.92 m off its plan, bubble 0.60 m: held", 10.4, 5))
    model.add_event(Note("t=9.0 s pause: stopping on the plan"))
    return model


def test_the_map_draws_drones_where_they_are_and_trouble_in_red(digits):
    model = _model(digits)
    canvas, legend = draw(model, MapState(), 80, 13)
    lit = sum(ch != " " for line in canvas.lines() for ch in line)
    assert lit > 16 and "top view" in legend
    assert canvas.styles[6] == "bold red" and (canvas.rank == 6).sum() >= 2  # the lost and the held drones
    assert (canvas.rank == 5).any()  # drone 7 has used most of its bubble: the bubble is drawn
    assert (canvas.rank == 4).sum() >= 1  # the spares
    side, legend = draw(model, MapState(view="audience"), 80, 13)
    assert "audience view" in legend and side.lines() != canvas.lines()


def test_the_fence_view_names_the_drones_nearest_each_layer(digits):
    assert layer_lines(ConsoleModel()) == []  # not attached yet: nothing to say
    lines = {line.layer: line for line in layer_lines(_model(digits))}
    assert list(lines) == ["bubble", "predictive", "hard (PX4)"]
    assert lines["bubble"].nearest[0] == (7, pytest.approx(0.1))  # 0.5 m of a 0.6 m bubble used
    assert "ceiling 40 m" in lines["hard (PX4)"].rule and "land" in lines["hard (PX4)"].rule
    # Three drones 20 m up in a fence x in [-30, 30], y in [-10, 30]: one in the middle, two 5 m
    # from the sides, one of them flying at the side at 2 m/s: its stopping point is
    # 2 (0.3 + 2 / (2 * 4)) = 1.1 m further on, 2 m of margin before that.
    model = ConsoleModel(layers=FenceLayers(0.6, 2.0, 4.0, 0.3, FENCE))
    states = [
        _row_state(1, 0, (0.0, 10.0, 20.0), (0.0, 10.0, 20.0)),
        _row_state(2, 1, (25.0, 10.0, 20.0), (25.0, 10.0, 20.0), vel=(2.0, 0.0, 0.0)),
        _row_state(3, 2, (-25.0, 10.0, 20.0), (-25.0, 10.0, 20.0)),
    ]
    model.update(Status("flying", "Show", 3, 5.0, 60.0, 0, 1), states)
    lines = {line.layer: line for line in layer_lines(model)}
    assert lines["predictive"].nearest == ((2, pytest.approx(1.9)), (3, pytest.approx(3.0)), (1, pytest.approx(18.0)))
    assert [s for s, _ in lines["hard (PX4)"].nearest] in ([2, 3, 1], [3, 2, 1])
    assert [m for _, m in lines["hard (PX4)"].nearest] == pytest.approx([5.0, 5.0, 20.0])


def screen_text(app) -> str:
    """The screen as text, from Textual's SVG screenshot: one line a row, trailing spaces cut."""
    svg = app.export_screenshot()
    width, height = app.size
    grid = [[" "] * width for _ in range(height)]
    for x, line, text in re.findall(
        r'<text class="[^"]*" x="([\d.]+)" y="[\d.]+" textLength="[\d.]+" clip-path="url\(#[^"]*-line-(\d+)\)">(.*?)</text>',
        svg,
        flags=re.S,
    ):
        col = round(float(x) / 12.2)
        for k, ch in enumerate(html.unescape(text).replace("\n", "")):
            if int(line) < height and col + k < width:
                grid[int(line)][col + k] = " " if ch == "\xa0" else ch
    return "\n".join("".join(row).rstrip() for row in grid) + "\n"


@pytest.mark.parametrize("size", [(80, 24), (160, 48)])
@pytest.mark.parametrize("tab", ["inventory", "map", "audience", "fences"])
def test_the_main_screens_look_as_they_did(digits, tmp_path, size, tab):
    """Snapshots of the views at 80x24 and 160x48, from a fixed model (no service)."""

    async def main():
        app = ConsoleApp(tmp_path / "nobody.sock")
        async with app.run_test(size=size) as pilot:
            app.workers.cancel_group(app, "attach")
            await pilot.pause()
            app.model = _model(digits)
            app.query_one(MapView).model = app.model
            app.query_one("#timeline").update(app.model.clock_line())
            app.show_model()
            app.action_tab("map" if tab == "audience" else tab)
            await pilot.pause()
            if tab == "audience":
                await pilot.press("v")  # the map has the focus: its own key
            last = None
            for _ in range(40):  # until the footer has caught up with the focus and nothing moves
                await pilot.pause(0.05)
                text = screen_text(app)
                if text == last and "palette" in text:
                    return text
                last = text
            return text

    got = asyncio.run(main())
    name = f"console_{tab}_{size[0]}x{size[1]}.txt"
    if os.environ.get("DLS_SNAPSHOTS") == "update":
        (SNAPSHOTS / name).write_text(got)
    want = (SNAPSHOTS / name).read_text()
    (tmp_path / name).write_text(got)
    assert got == want, (
        f"the {tab} screen at {size[0]}x{size[1]} changed: compare {tmp_path / name} with {SNAPSHOTS / name}"
    )
    assert digits.name in got and "Drones [1]" in got and "Map [2]" in got


def test_the_command_palette_offers_the_consoles_commands_and_runs_them(digits, tmp_path):
    async def main():
        app = ConsoleApp(tmp_path / "nobody.sock")
        async with app.run_test(size=(120, 40)) as pilot:
            app.workers.cancel_group(app, "attach")
            titles = [c.title for c in app.get_system_commands(app.screen)]
            assert {"Abort to the ground", "Show the map", "Kill the selected drone"} <= set(titles)
            await pilot.press("ctrl+p")
            await pilot.pause()
            await pilot.press(*"show the map")
            await pilot.pause(0.5)
            await pilot.press("enter")
            for _ in range(40):
                await pilot.pause(0.05)
                if app.query_one("#tabs").active == "map-tab":
                    break
            return app.query_one("#tabs").active, app.focused

    active, focused = asyncio.run(main())
    assert active == "map-tab" and isinstance(focused, MapView)
