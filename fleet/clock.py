"""The show clock, and what the drones fly on it.

One start instant ``t0`` on CLOCK_MONOTONIC (which every process on the machine reads alike, so
GCS worker shards share it); the clock's seconds since then drive a ``Leg``: the show itself,
possibly warped by pauses, or the certified way down after an abort. A clock with a ``scale``
below 1 runs slower than real time, with a simulator at the same speed: big shows on small
machines (``dls fly --sim --time-scale``); its seconds, instants and sleeps are all show seconds.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from planner.lights import LightProgram
from planner.trajectory import Trajectory
from planner.warp import Warp


@dataclass
class ShowClock:
    """The fleet's one source of time. ``real`` is CLOCK_MONOTONIC (tests may drive it): link
    ages, message arrivals and network timeouts are real seconds. Show seconds are ``real`` times
    ``scale``; ``t0`` is the start instant on them."""

    t0: float | None = None
    real: Callable[[], float] = time.monotonic
    scale: float = 1.0

    def now(self) -> float:
        """Now in show seconds (the axis ``t0`` lies on)."""
        return self.real() * self.scale

    def at(self, monotonic_s: float) -> float:
        """A CLOCK_MONOTONIC instant (a message's arrival) on this clock."""
        return monotonic_s * self.scale

    def age_s(self, stamp_s: float) -> float:
        """Show seconds since a CLOCK_MONOTONIC instant ``stamp_s``."""
        return (self.real() - stamp_s) * self.scale

    def deadline(self, real_s: float) -> Deadline:
        """``real_s`` real seconds from now (an exchange with a drone or a network wait)."""
        return Deadline(self.real() + real_s, self.real)

    async def sleep(self, show_s: float) -> None:
        await asyncio.sleep(max(0.0, show_s) / self.scale)

    def elapsed(self, now: float | None = None) -> float:
        return (self.now() if now is None else now) - self.t0

    def start_in(self, lead_s: float) -> float:
        self.t0 = self.now() + lead_s
        return self.t0


@dataclass(frozen=True)
class Deadline:
    """An instant on a clock's ``real`` time, for waits that give up."""

    end_s: float
    real: Callable[[], float] = time.monotonic

    def left_s(self) -> float:
        return self.end_s - self.real()

    def passed(self) -> bool:
        return self.left_s() <= 0.0


@dataclass(frozen=True)
class Leg:
    """A trajectory flown from clock time ``start_s`` through ``warp`` (before it, ``previous``
    is flown). Its rows are show slots, or with ``slot_rows`` the listed slots (row k flies slot
    ``slot_rows[k]``). Lights follow the show's program on show time, or stay at ``colors`` (per
    slot) on a way out. With ``tau_offset_s`` the trajectory begins at that show time on the
    show's own warp (a way out certified against everyone's plan in show time stays so through
    any pause or resume); before it, ``previous`` is flown."""

    trajectory: Trajectory
    start_s: float = 0.0
    warp: Warp = field(default_factory=Warp)
    slot_rows: np.ndarray | None = None
    colors: np.ndarray | None = None
    kind: str = "show"
    previous: Leg | None = None
    tau_offset_s: float = 0.0

    @cached_property
    def _row_of_slot(self) -> dict[int, int]:
        return {int(s): k for k, s in enumerate(self.slot_rows)}

    def rows(self, slots: list[int]) -> np.ndarray:
        if self.slot_rows is None:
            return np.asarray(slots, dtype=np.intp)
        return np.array([self._row_of_slot[s] for s in slots], dtype=np.intp)

    def state(self, t_s: float) -> tuple[float, float, float]:
        """Show time on this leg's trajectory, its rate and the rate's derivative."""
        tau, r, dr, _ = self.warp.state(t_s - self.start_s)
        return tau - self.tau_offset_s, r, dr

    def _before(self, t_s: float) -> bool:
        """Whether clock time ``t_s`` comes before this leg (``previous`` is flown then)."""
        return self.previous is not None and (t_s < self.start_s or (self.tau_offset_s > 0 and self.state(t_s)[0] < 0))

    def _on_trajectory(self, tau: float) -> float:
        return min(max(tau, 0.0), self.trajectory.duration_s)

    def positions(self, t_s: float, slots: list[int]) -> np.ndarray:
        """Where these slots are at clock time ``t_s`` (show frame)."""
        if self._before(t_s):
            return self.previous.positions(t_s, slots)
        return self.trajectory.evaluate(self._on_trajectory(self.state(t_s)[0]))[self.rows(slots)]

    def kinematics(self, t_s: float, slots: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (show frame) of these slots at clock time ``t_s``."""
        if self._before(t_s):
            return self.previous.kinematics(t_s, slots)
        tau, r, dr = self.state(t_s)
        rows, tau = self.rows(slots), self._on_trajectory(tau)
        p, v, a = (self.trajectory.evaluate(tau, d)[rows] for d in (0, 1, 2))
        return p, v * r, a * r * r + v * dr

    def colors_at(self, t_s: float, lights: LightProgram) -> np.ndarray:
        """Every show slot's colour: the show's program on show time (held while paused), or the
        colours a way out keeps."""
        if self.colors is not None:
            return self.colors
        return lights.evaluate(self.state(t_s)[0])

    def ended(self, t_s: float, hold_s: float = 1.0) -> bool:
        """``hold_s`` past the end of its trajectory (a paused leg never ends)."""
        return self.state(t_s)[0] > self.trajectory.duration_s + hold_s

    def warped(self, warp: Warp) -> Leg:
        return replace(self, warp=warp)
