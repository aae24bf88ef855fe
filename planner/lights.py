"""LED programs: per-drone colour keyframes, linearly faded between, synchronised with motion."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: LED keyframes sit on Skybrush's 50 fps frame grid, so exported light programs are exact.
FRAMES_PER_S = 50


@dataclass(frozen=True)
class LightProgram:
    times_s: np.ndarray  # (K,) non-decreasing; equal neighbours make a step
    colors_rgb: np.ndarray  # (K, N, 3) uint8

    def steps_in(self, after_s: float, until_s: float) -> np.ndarray:
        """Show times of the steps (instant changes) in (after_s, until_s]."""
        times = self.times_s
        steps = times[1:][np.diff(times) == 0]
        return np.unique(steps[(steps > after_s) & (steps <= until_s)])

    def evaluate(self, t_s: float) -> np.ndarray:
        """Every drone's colour at ``t_s`` (N, 3) uint8; at a step, the colour after it."""
        times = self.times_s
        k = int(np.searchsorted(times, t_s, side="right")) - 1
        if k < 0:
            return self.colors_rgb[0]
        if k >= len(times) - 1:
            return self.colors_rgb[-1]
        span = times[k + 1] - times[k]
        w = 0.0 if span <= 0 else (t_s - times[k]) / span
        mixed = (1 - w) * self.colors_rgb[k].astype(float) + w * self.colors_rgb[k + 1].astype(float)
        return np.rint(mixed).astype(np.uint8)


class LightBuilder:
    """Collects keyframes while a show is laid out stage by stage."""

    def __init__(self, drones: int) -> None:
        self.times: list[float] = [0.0]
        self.colors: list[np.ndarray] = [np.zeros((drones, 3), dtype=np.uint8)]

    @property
    def current(self) -> np.ndarray:
        return self.colors[-1]

    def key(self, t_s: float, colors: np.ndarray) -> None:
        self.times.append(max(self.times[-1], round(float(t_s) * FRAMES_PER_S) / FRAMES_PER_S))
        self.colors.append(np.ascontiguousarray(colors, dtype=np.uint8))

    def build(self) -> LightProgram:
        return LightProgram(np.array(self.times), np.stack(self.colors))
