"""All drones' trajectories for a whole show, as a sequence of stages on one clock.

A stage is either a synchronised straight-line move (``LineStage``: p_i = a_i + s(t) d_i, one
shared profile) or a hold. Both are exact polynomials in time, so positions, velocities,
accelerations and jerks come out in closed form for every drone at once, and the separation
certificate can work on the geometry directly instead of on samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.timing import Profile


@dataclass(frozen=True)
class LineStage:
    name: str
    start_m: np.ndarray  # (N, 3)
    delta_m: np.ndarray  # (N, 3)
    profile: Profile

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s

    @property
    def end_m(self) -> np.ndarray:
        return self.start_m + self.delta_m

    def evaluate(self, t_s: float, derivative: int = 0) -> np.ndarray:
        if derivative == 0:
            return self.start_m + float(self.profile.evaluate(t_s)) * self.delta_m
        return float(self.profile.evaluate(t_s, derivative)) * self.delta_m


@dataclass(frozen=True)
class HoldStage:
    name: str
    pos_m: np.ndarray  # (N, 3)
    duration_s: float

    @property
    def start_m(self) -> np.ndarray:
        return self.pos_m

    @property
    def end_m(self) -> np.ndarray:
        return self.pos_m

    def evaluate(self, t_s: float, derivative: int = 0) -> np.ndarray:
        return self.pos_m if derivative == 0 else np.zeros_like(self.pos_m)


Stage = LineStage | HoldStage


@dataclass(frozen=True)
class Trajectory:
    stages: tuple[Stage, ...]

    @property
    def drones(self) -> int:
        return len(self.stages[0].start_m)

    @property
    def starts_s(self) -> np.ndarray:
        """Start time of each stage, and the end of the show last: (stages + 1,)."""
        return np.concatenate([[0.0], np.cumsum([s.duration_s for s in self.stages])])

    @property
    def duration_s(self) -> float:
        return float(self.starts_s[-1])

    def evaluate(self, t_s: float, derivative: int = 0) -> np.ndarray:
        """Position (0), velocity (1), acceleration (2) or jerk (3) of every drone at ``t_s``: (N, 3)."""
        starts = self.starts_s
        k = int(np.clip(np.searchsorted(starts, t_s, side="right") - 1, 0, len(self.stages) - 1))
        return self.stages[k].evaluate(float(t_s) - starts[k], derivative)

    def sample(self, times_s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """(T, N, 3) at the given times."""
        return np.stack([self.evaluate(t, derivative) for t in np.asarray(times_s, dtype=float)])
