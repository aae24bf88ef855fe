"""Skybrush's light bytecode: 50 frames a second, durations as unsigned LEB128 varints.

``decode`` runs a program into keyframes; ``encode`` writes keyframes back. Keyframes are
``(times_s, colors)`` where consecutive entries fade linearly and an entry repeated at the same
time is a step.
"""

from __future__ import annotations

import numpy as np

from planner import budget
from planner.errors import InputError

FPS = 50
END, NOP, SLEEP, WAIT_UNTIL, SET_COLOR, SET_GRAY, SET_BLACK, SET_WHITE = range(8)
FADE_TO_COLOR, FADE_TO_GRAY, FADE_TO_BLACK, FADE_TO_WHITE, LOOP_BEGIN, LOOP_END, RESET_CLOCK = range(8, 15)
SET_COLOR_FROM_CHANNELS, FADE_TO_COLOR_FROM_CHANNELS, JUMP, TRIGGERED_JUMP, SET_PYRO, SET_PYRO_ALL = range(16, 22)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


class _Program:
    def __init__(self, data: bytes, where: str) -> None:
        self.data, self.pc, self.where = data, 0, where

    def byte(self) -> int:
        if self.pc >= len(self.data):
            raise InputError(f"{self.where}: light program ends in the middle of an instruction; the file is damaged")
        b = self.data[self.pc]
        self.pc += 1
        return b

    def varint(self) -> int:
        value = shift = 0
        while True:
            b = self.byte()
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value


def decode(data: bytes, where: str = "lights", until_s: float = 3600.0) -> tuple[np.ndarray, np.ndarray]:
    """Keyframes of a light program, run until END or ``until_s`` (for endless loops).

    As libskybrush's player runs it: a fade starts from the colour the last command left,
    WAIT_UNTIL counts from the last RESET_CLOCK, a JUMP forgets open loops. Colours taken from RC
    channels are black (nothing drives the channels before the show) and a triggered jump never
    fires; pyro commands are read past."""
    prog = _Program(data, where)
    frame, color, origin = 0, (0, 0, 0), 0
    times, colors = [0.0], [color]
    loops: list[list[int]] = []
    limit = int(until_s * FPS)
    steps = 0

    def hold(frames: int) -> None:
        nonlocal frame
        frame += frames

    def step_to(new: tuple[int, int, int], frames: int) -> None:
        nonlocal color
        times.append(frame / FPS), colors.append(color)
        times.append(frame / FPS), colors.append(new)
        color = new
        hold(frames)
        times.append(frame / FPS), colors.append(color)

    def fade_to(new: tuple[int, int, int], frames: int) -> None:
        nonlocal color
        times.append(frame / FPS), colors.append(color)
        hold(frames)
        color = new
        times.append(frame / FPS), colors.append(color)

    while prog.pc < len(data) and frame <= limit:
        steps += 1
        if steps > 1_000_000 or len(times) > budget.MAX_LIGHT_KEYS:
            raise InputError(
                f"{where}: light program is longer than dls reads ({budget.MAX_LIGHT_KEYS} colour changes); check its loops"
            )
        op = prog.byte()
        if op == END:
            break
        if op == NOP:
            continue
        if op == SLEEP:
            hold(prog.varint())
        elif op == WAIT_UNTIL:
            frame = max(frame, origin + prog.varint())
        elif op == SET_COLOR:
            rgb = (prog.byte(), prog.byte(), prog.byte())
            step_to(rgb, prog.varint())
        elif op == SET_GRAY:
            g = prog.byte()
            step_to((g, g, g), prog.varint())
        elif op in (SET_BLACK, SET_WHITE):
            step_to((0, 0, 0) if op == SET_BLACK else (255, 255, 255), prog.varint())
        elif op == FADE_TO_COLOR:
            rgb = (prog.byte(), prog.byte(), prog.byte())
            fade_to(rgb, prog.varint())
        elif op == FADE_TO_GRAY:
            g = prog.byte()
            fade_to((g, g, g), prog.varint())
        elif op in (FADE_TO_BLACK, FADE_TO_WHITE):
            fade_to((0, 0, 0) if op == FADE_TO_BLACK else (255, 255, 255), prog.varint())
        elif op == LOOP_BEGIN:
            loops.append([prog.pc, prog.byte()])
            loops[-1][0] = prog.pc
        elif op == LOOP_END:
            if not loops:
                raise InputError(f"{where}: light program has LOOP_END without LOOP_BEGIN; the file is damaged")
            start, count = loops[-1]
            if count == 1:
                loops.pop()
            else:
                if count > 1:
                    loops[-1][1] = count - 1
                prog.pc = start
        elif op == RESET_CLOCK:
            origin = frame
        elif op in (SET_COLOR_FROM_CHANNELS, FADE_TO_COLOR_FROM_CHANNELS):
            prog.byte(), prog.byte(), prog.byte()
            (step_to if op == SET_COLOR_FROM_CHANNELS else fade_to)((0, 0, 0), prog.varint())
        elif op == JUMP:
            target = prog.varint()
            if target >= len(data):
                raise InputError(f"{where}: light program jumps to byte {target}, past its end; the file is damaged")
            prog.pc, loops = target, []
        elif op == TRIGGERED_JUMP:
            if prog.byte() & 0x30:
                prog.varint()
        elif op in (SET_PYRO, SET_PYRO_ALL):
            prog.byte()
        else:
            raise InputError(
                f"{where}: unknown light instruction 0x{op:02x} at byte {prog.pc - 1}; the file is damaged or newer than dls"
            )
    times.append(frame / FPS), colors.append(color)
    t, c = np.array(times), np.array(colors, dtype=np.uint8)
    repeat = np.r_[False, (t[1:] == t[:-1]) & (c[1:] == c[:-1]).all(axis=1)]
    return t[~repeat], c[~repeat]


def encode(times_s: np.ndarray, colors: np.ndarray) -> bytes:
    """A program that reproduces keyframes (fades between entries, steps at repeated times)."""
    frames = np.rint(np.asarray(times_s) * FPS).astype(int)
    out = bytearray([SET_COLOR, *map(int, colors[0])]) + _varint(0)
    sleep = 0
    for k in range(1, len(frames)):
        d = int(frames[k] - frames[k - 1])
        same = bool((colors[k] == colors[k - 1]).all())
        if same:
            sleep += d
            continue
        if sleep:
            out += bytes([SLEEP]) + _varint(sleep)
            sleep = 0
        op = SET_COLOR if d == 0 else FADE_TO_COLOR
        out += bytes([op, *map(int, colors[k])]) + _varint(d)
    if sleep:
        out += bytes([SLEEP]) + _varint(sleep)
    return bytes(out + bytes([END]))
