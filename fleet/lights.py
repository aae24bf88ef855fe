"""How a drone's colour reaches its LED, and when to send it.

Stock PX4 drops LED_CONTROL (it is not in PX4's dialect). Its own path to a light is an output
whose function is "Peripheral via Actuator Set n" (``<driver>_FUNC<output>`` = 300 + n):
MAV_CMD_DO_SET_ACTUATOR sets sets 1-6 in one command (param1-6, NaN leaves one unchanged,
param7 = 0), and PX4's mixer drives the output linearly from its MIN (value -1) to its MAX (+1)
while the vehicle is armed, or prearmed (COM_PREARM_MODE 2: lights on the ground as well);
otherwise the output sits at its disarmed value. Three outputs into an RGB LED driver make a light
PX4 controls itself (PX4's src/lib/mixer_module). PX4 reports its outputs in
ACTUATOR_OUTPUT_STATUS, so the flown colour can be read back and compared with the plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from fleet.networks import MAX_IDS_PER_NETWORK, DroneId
from planner.fields import Fields, read_toml
from planner.lights import FRAMES_PER_S, LightProgram

KINDS = ("actuator", "led-control", "none")
#: PX4's output function of "Peripheral via Actuator Set 1" (sets 1-6 are 301-306).
ACTUATOR_SET_FUNCTION = 300
#: COM_PREARM_MODE "Always": non-throttle outputs (the light) are live while disarmed.
PREARM_ALWAYS = 2
#: PX4's PWM range for a function output when the driver has no MIN/MAX parameter (SITL's pwm_out_sim).
PWM_RANGE_US = (1000.0, 2000.0)
#: A flown colour agrees with the plan when within this many levels of what the plan showed at
#: some instant of the last Skybrush frame.
TOLERANCE_LEVELS = 4
FRAME_S = 1.0 / FRAMES_PER_S
#: A colour unchanged this long is sent again: the commands are not acknowledged on the hot path,
#: so a lost one is mended by the next.
REFRESH_S = 1.0
#: A fade is streamed as steps; a step shows the colour of the middle of the interval until the
#: next one (when the fade is straight there, within this many levels).
STRAIGHT_LEVELS = 2.0


@dataclass(frozen=True)
class LightChannel:
    """One drone's light: what carries its colour and how levels become actuator values."""

    kind: str = "actuator"
    #: Actuator sets for red, green and blue (the 1..6 of "Peripheral via Actuator Set n").
    sets: tuple[int, int, int] = (1, 2, 3)
    #: The output driver's parameter prefix (PWM_MAIN on an FMU and in SITL, PWM_AUX on an IO
    #: board, UAVCAN_EC, ...) and the output numbers wired to the LED driver's R, G, B inputs.
    driver: str = "PWM_MAIN"
    outputs: tuple[int, int, int] = (5, 6, 7)
    #: Actuator values for level 0 and 255, and the gamma between: value = off + (full - off) * (level/255)^gamma.
    value_off: float = -1.0
    value_full: float = 1.0
    gamma: float = 1.0
    #: Preflight assigns the light's functions to outputs that are Disabled (never to one in use).
    assign: bool = True
    #: At most this many light commands a second to one drone.
    budget_hz: float = 10.0
    #: How often PX4 is asked for ACTUATOR_OUTPUT_STATUS to check the flown colours (0: never).
    feedback_hz: float = 4.0

    def function_params(self) -> list[tuple[str, int]]:
        """(parameter, function it must hold) for R, G, B."""
        return [(f"{self.driver}_FUNC{o}", ACTUATOR_SET_FUNCTION + s) for o, s in zip(self.outputs, self.sets)]

    def values(self, rgb) -> np.ndarray:
        """Actuator values (..., 3) for colours (..., 3) in levels 0-255."""
        level = np.clip(np.asarray(rgb, dtype=float) / 255.0, 0.0, 1.0)
        return self.value_off + (self.value_full - self.value_off) * level**self.gamma

    def levels(self, outputs_us, lo_us: np.ndarray, hi_us: np.ndarray) -> np.ndarray:
        """The colour (..., 3), in levels, that outputs (..., 3) in µs show: PX4's linear mapping
        of values to [MIN, MAX] undone, then ours."""
        value = 2.0 * (np.asarray(outputs_us, dtype=float) - lo_us) / (hi_us - lo_us) - 1.0
        span = self.value_full - self.value_off
        level = np.clip((value - self.value_off) / span, 0.0, 1.0) ** (1.0 / self.gamma)
        return 255.0 * level

    def command(self, rgb) -> list[float | None]:
        """MAV_CMD_DO_SET_ACTUATOR's seven parameters for a colour: sets not ours are None (NaN
        on the wire: left unchanged)."""
        params: list[float | None] = [None] * 6 + [0.0]
        for s, v in zip(self.sets, self.values(rgb).tolist()):
            params[s - 1] = round(v, 5)
        return params


@dataclass(frozen=True)
class Lights:
    """The fleet's light channels: one for every drone unless a system id has its own."""

    default: LightChannel = LightChannel()
    by_sysid: dict[int, LightChannel] = field(default_factory=dict)

    def channel(self, sysid: int) -> LightChannel:
        return self.by_sysid.get(sysid, self.default)

    def with_kind(self, kind: str) -> Lights:
        """Every drone on ``kind`` (``dls fly --lights``), keeping the wiring the file gave."""
        return Lights(replace(self.default, kind=kind), {k: replace(c, kind=kind) for k, c in self.by_sysid.items()})


def _channel(table: Fields, base: LightChannel) -> LightChannel:
    sets = table.get("sets", list(base.sets))
    outputs = table.get("outputs", list(base.outputs))
    for key, got, top in (("sets", sets, 6), ("outputs", outputs, 16)):
        if not (
            isinstance(got, list) and len(got) == 3 and all(isinstance(v, int) and not isinstance(v, bool) for v in got)
        ):
            raise table.fail(
                key, f"must be three whole numbers for red, green, blue, got {got!r}", f"write {key} = [1, 2, 3]"
            )
        if not all(1 <= v <= top for v in got) or len(set(got)) < 3:
            raise table.fail(
                key, f"{got!r} must be three different numbers from 1 to {top}", f"give e.g. {key} = [1, 2, 3]"
            )
    channel = LightChannel(
        kind=table.text("channel", base.kind, choices=KINDS),
        sets=tuple(sets),
        driver=table.text("driver", base.driver),
        outputs=tuple(outputs),
        value_off=table.number("value_off", base.value_off, minimum=-1.0, maximum=1.0),
        value_full=table.number("value_full", base.value_full, minimum=-1.0, maximum=1.0),
        gamma=table.number("gamma", base.gamma, minimum=0.2, maximum=5.0),
        assign=table.get("assign", base.assign),
        budget_hz=table.number("budget_hz", base.budget_hz, minimum=1.0, maximum=50.0, unit="commands a second"),
        feedback_hz=table.number("feedback_hz", base.feedback_hz, minimum=0.0, maximum=50.0, unit="Hz"),
    )
    if not isinstance(channel.assign, bool):
        raise table.fail("assign", f"must be true or false, got {channel.assign!r}", "write assign = true")
    if not channel.driver.replace("_", "").isalnum() or not channel.driver.isupper():
        raise table.fail("driver", f"{channel.driver!r} is not a parameter prefix", 'write e.g. driver = "PWM_MAIN"')
    if channel.value_off == channel.value_full:
        raise table.fail("value_full", "equals value_off, so every level gives the same output", "give e.g. 1.0")
    return channel


def load_lights(text: str, source: str) -> Lights:
    """A ``[lights]`` table (configs/lights.toml) and its ``[lights.drone.NUMBER]`` overrides."""
    table = Fields(source, "lights", read_toml(text, source).get("lights", {}))
    drones = table.table("drone")
    default = _channel(table, LightChannel())
    table.done()
    by_sysid = {}
    for key in list(drones.data):
        if not key.isdigit() or not 1 <= DroneId.of(int(key)).sysid <= MAX_IDS_PER_NETWORK:
            raise drones.fail(
                key, "is not a drone number", "name drones by system id (or 1000 x network + id), e.g. [lights.drone.7]"
            )
        own = drones.table(key)
        by_sysid[int(key)] = _channel(own, default)
        own.done()
    return Lights(default, by_sysid)


class LightStream:
    """When to send each drone its colour, within its budget: at a change, or along a fade as
    steps about 1/``budget_hz`` apart showing the middle of the coming interval, and again after
    REFRESH_S unchanged. No drone gets more than ``budget_hz`` commands in any second. Arrays are
    per drone, in the order the caller keeps."""

    def __init__(self, count: int, budget_hz) -> None:
        budget = np.broadcast_to(np.asarray(budget_hz, dtype=float), (count,))
        self.min_gap_s = 1.0 / budget
        self.per_second = np.floor(budget).astype(int)
        #: The last sends' times per drone, oldest first (as many as the largest budget allows).
        self.history = np.full((count, int(self.per_second.max(initial=1))), -math.inf)
        self.sent = np.full((count, 3), -100.0)

    def due(
        self, t_s: float, drones: np.ndarray, now: np.ndarray, middle: np.ndarray, later: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Which of ``drones`` (indices) to send to at clock time ``t_s`` (positions in
        ``drones``) and their colours, from the planned colours now, half a budget interval
        later and a whole one later (each (len(drones), 3))."""
        straight = np.abs(middle - (now + later) / 2.0).max(axis=1) <= STRAIGHT_LEVELS
        target = np.where(straight[:, None], middle, now)
        wrong = np.abs(target - self.sent[drones]).max(axis=1) >= 1.0
        history = self.history[drones]
        since = t_s - history[:, -1]
        window_open = t_s - history[np.arange(len(drones)), -self.per_second[drones]] >= 1.0
        spaced = since >= self.min_gap_s[drones] - 1e-3
        send = np.flatnonzero(window_open & spaced & (wrong | (since >= REFRESH_S)))
        rows = drones[send]
        self.history[rows] = np.column_stack([history[send, 1:], np.full(len(send), t_s)])
        self.sent[rows] = target[send]
        return send, np.rint(target[send]).astype(int)


@dataclass(frozen=True)
class ColourTrace:
    """One drone's light over a flight: when PX4 reported its outputs (clock time), the colour
    they showed, the plan's colour then, and the error: the fewest levels (largest channel) by
    which the flown colour missed what the plan showed at some instant of the frame before."""

    t_s: np.ndarray
    flown_rgb: np.ndarray
    planned_rgb: np.ndarray
    error_levels: np.ndarray

    def share_within(self) -> float:
        judged = np.isfinite(self.error_levels)
        return float((self.error_levels[judged] <= TOLERANCE_LEVELS).mean()) if judged.any() else math.nan


#: A colour log's slot for a record row that follows no program (leaving the show dark, or on a
#: way out with colours of its own), and for one not flying at that tick.
OFF_PROGRAM, NOT_FLYING = -1, -2


class ColourLog:
    """Per streaming tick, each record row's planned colour, the show slot whose light program
    it follows (or OFF_PROGRAM, NOT_FLYING) and the program's show time: enough to say what a
    drone should have shown at any instant, steps included. A kilobyte a tick for 200 rows."""

    def __init__(self) -> None:
        self.t_s: list[float] = []
        self.show_time_s: list[float] = []
        self.rgb: list[np.ndarray] = []  # (rows, 3) uint8
        self.slots: list[np.ndarray] = []  # (rows,) int16
        self._stacked: tuple[np.ndarray, np.ndarray] | None = None

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The ticks' colours and slots as (T, rows, 3) and (T, rows), stacked once after the last tick."""
        if self._stacked is None or len(self._stacked[1]) != len(self.slots):
            self._stacked = np.stack(self.rgb), np.stack(self.slots)
        return self._stacked

    def add(self, t_s: float, show_time_s: float, rgb: np.ndarray, slots: np.ndarray) -> None:
        self.t_s.append(t_s), self.show_time_s.append(show_time_s)
        self.rgb.append(np.asarray(rgb, dtype=np.uint8)), self.slots.append(np.asarray(slots, dtype=np.int16))

    def planned(self, row: int, t_s: np.ndarray, program: LightProgram) -> np.ndarray:
        """Row ``row``'s planned colours (T, 3) at clock times ``t_s``; NaN where it was not
        flying, and outside the ticks."""
        ticks = np.asarray(self.t_s)
        k = np.searchsorted(ticks, t_s, side="right") - 1
        outside = (k < 0) | (t_s > ticks[-1])
        k = np.clip(k, 0, len(ticks) - 1)
        rgb, all_slots = self._arrays()
        out, slots = rgb[k, row].astype(float), all_slots[k, row].astype(int)
        tau = np.asarray(self.show_time_s)
        nxt = np.minimum(k + 1, len(ticks) - 1)
        on = (slots >= 0) & np.isfinite(tau[k]) & np.isfinite(tau[nxt])
        if on.any():
            w = np.clip((t_s - ticks[k]) / np.maximum(ticks[nxt] - ticks[k], 1e-9), 0.0, 1.0)
            out[on] = program_colours(program, (tau[k] + w * (tau[nxt] - tau[k]))[on], slots[on])
        out[outside | (slots == NOT_FLYING)] = np.nan
        return out

    def trace(self, row: int, t_s, flown_rgb, program: LightProgram) -> ColourTrace:
        t_s, flown_rgb = np.asarray(t_s, dtype=float), np.asarray(flown_rgb, dtype=float).reshape(-1, 3)
        if not self.t_s or not len(t_s):
            empty = np.full(len(t_s), np.nan)
            return ColourTrace(t_s, flown_rgb, np.full((len(t_s), 3), np.nan), empty)
        windows = [self.planned(row, t_s - dt, program) for dt in np.linspace(0.0, FRAME_S, 5)]
        error = np.stack([np.abs(w - flown_rgb).max(axis=1) for w in windows]).min(axis=0)
        return ColourTrace(t_s, flown_rgb, windows[0], error)


def program_colours(program: LightProgram, t_s: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Slot ``slots[i]``'s colour at show time ``t_s[i]``: LightProgram.evaluate, vectorised."""
    times, colours = program.times_s, program.colors_rgb
    k = np.clip(np.searchsorted(times, t_s, side="right") - 1, 0, len(times) - 1)
    nxt = np.minimum(k + 1, len(times) - 1)
    span = times[nxt] - times[k]
    w = np.clip((t_s - times[k]) / np.where(span > 0, span, 1.0), 0.0, 1.0) * (span > 0)
    return np.rint((1 - w)[:, None] * colours[k, slots] + w[:, None] * colours[nxt, slots])


def colour_summary(traces: dict[int, ColourTrace]) -> dict:
    """The flight report's light figures: the share of samples within TOLERANCE_LEVELS after one
    frame, over the fleet and per drone (system id), and each drone's worst error."""
    judged = {k: np.isfinite(c.error_levels) for k, c in traces.items()}
    total = sum(int(j.sum()) for j in judged.values())
    within = sum(int((c.error_levels[judged[k]] <= TOLERANCE_LEVELS).sum()) for k, c in traces.items())
    return {
        "samples": total,
        "share_within": within / total if total else None,
        "tolerance_levels": TOLERANCE_LEVELS,
        "frame_s": FRAME_S,
        "per_drone": {
            str(k): {
                "samples": int(judged[k].sum()),
                "share_within": c.share_within() if judged[k].any() else None,
                "worst_levels": float(c.error_levels[judged[k]].max()) if judged[k].any() else None,
            }
            for k, c in sorted(traces.items())
        },
    }


def max_per_second(times_s: list[float]) -> int:
    """The most commands in any one-second window."""
    t = np.sort(np.asarray(times_s, dtype=float))
    return int((np.searchsorted(t, t + 1.0 - 1e-9, side="left") - np.arange(len(t))).max()) if len(t) else 0


def function_name(value: int) -> str:
    """PX4's name of an output function (src/lib/mixer_module/output_functions.yaml)."""
    for start, count, name in ((101, 12, "Motor"), (201, 8, "Servo"), (301, 6, "Peripheral via Actuator Set")):
        if start <= value < start + count:
            return f"{name} {value - start + 1}"
    return {0: "Disabled", 1: "Constant Min", 2: "Constant Max", 400: "Landing Gear", 401: "Parachute"}.get(
        value, f"function {value}"
    )
