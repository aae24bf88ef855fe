"""All drones' trajectories for a whole show, as a sequence of stages on one clock.

A stage is a synchronised straight-line move (``LineStage``: p_i = a_i + s(t) d_i, one shared
profile), a hold, or per-drone piecewise cubics (``PolyStage``, for shows made elsewhere). All are
exact polynomials in time, so positions, velocities, accelerations and jerks come out in closed
form for every drone at once, and the separation certificate works on the polynomials.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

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


@dataclass(frozen=True)
class PolyStage:
    """Each drone on its own piecewise cubic (shows designed elsewhere: Bézier keypoints, samples).

    ``breaks_s`` (N, K+1) are each drone's local piece boundaries from 0 to the stage duration
    (rows with fewer pieces repeat their last break); ``coeffs`` (N, K, 4, 3) are ascending
    powers of the time since the piece's start.
    """

    name: str
    breaks_s: np.ndarray
    coeffs: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.breaks_s[:, -1].max())

    @property
    def start_m(self) -> np.ndarray:
        return self.coeffs[:, 0, 0]

    @property
    def end_m(self) -> np.ndarray:
        return self.evaluate(self.duration_s)

    def pieces_at(self, drones: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Piece index and time into it for each (drone, time) pair, vectorised."""
        n, k1 = self.breaks_s.shape
        span = self.duration_s + 1.0
        flat = (self.breaks_s[:, 1:-1] + np.arange(n)[:, None] * span).ravel() if k1 > 2 else np.zeros(0)
        t = np.clip(t_s, 0.0, self.duration_s)
        if k1 > 2:
            piece = np.searchsorted(flat, t + drones * span, side="right") - drones * (k1 - 2)
        else:
            piece = np.zeros(len(drones), dtype=np.intp)
        piece = np.clip(piece, 0, k1 - 2)
        return piece, t - self.breaks_s[drones, piece]

    def at(self, drones: np.ndarray, t_s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Position (or a derivative) of drone ``drones[k]`` at ``t_s[k]``: (P, 3)."""
        piece, tau = self.pieces_at(drones, t_s)
        c = self.coeffs[drones, piece]  # (P, 4, 3)
        tau = tau[:, None]
        if derivative == 0:
            return c[:, 0] + tau * (c[:, 1] + tau * (c[:, 2] + tau * c[:, 3]))
        if derivative == 1:
            out = c[:, 1] + tau * (2 * c[:, 2] + 3 * tau * c[:, 3])
        elif derivative == 2:
            out = 2 * c[:, 2] + 6 * tau * c[:, 3]
        elif derivative == 3:
            out = 6 * c[:, 3] + 0 * tau
        else:
            out = np.zeros_like(c[:, 0])
        outside = (np.asarray(t_s) < 0) | (np.asarray(t_s) > self.breaks_s[drones, -1])
        return np.where(outside[:, None], 0.0, out)

    def evaluate(self, t_s: float, derivative: int = 0) -> np.ndarray:
        n = len(self.breaks_s)
        return self.at(np.arange(n), np.full(n, float(t_s)), derivative)


@dataclass(frozen=True)
class RigidStage(PolyStage):
    """Per-drone cubics that follow a motion of the whole formation to within ``deviation_m``
    under which no pairwise distance falls below what it was at the start, give or take twice
    that: a rigid one (a turn, a path) or a growth about the centre (a beat)."""

    deviation_m: float = 0.0
    #: Whether the motion keeps the downwash metric too (a turn about the vertical does).
    keeps_vertical: bool = True


Stage = LineStage | HoldStage | PolyStage


@dataclass(frozen=True)
class Trajectory:
    stages: tuple[Stage, ...]

    @property
    def drones(self) -> int:
        return len(self.stages[0].start_m)

    @cached_property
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


def _stage_pieces(stage: Stage) -> tuple[np.ndarray, np.ndarray]:
    """A stage's pieces for every drone: local breaks (N, K+1) and power-basis cubics (N, K, 4, 3)."""
    if isinstance(stage, PolyStage):
        return stage.breaks_s, stage.coeffs
    n = len(stage.start_m)
    if isinstance(stage, HoldStage) or not len(stage.profile.coeffs):
        coeffs = np.zeros((n, 1, 4, 3))
        coeffs[:, 0, 0] = stage.start_m
        return np.tile([0.0, stage.duration_s], (n, 1)), coeffs
    p = stage.profile
    coeffs = p.coeffs[None, :, :, None] * stage.delta_m[:, None, None, :]  # s(t) scales each drone's delta
    coeffs[:, :, 0] += stage.start_m[:, None]
    return np.tile(p.breaks_s, (n, 1)), coeffs


def as_poly(trajectory: Trajectory, name: str = "show") -> PolyStage:
    """The whole trajectory as one PolyStage on the show clock (every drone on its own cubics)."""
    breaks, coeffs = [], []
    for stage, t0 in zip(trajectory.stages, trajectory.starts_s):
        b, c = _stage_pieces(stage)
        breaks.append(t0 + (b[:, 1:] if breaks else b))
        coeffs.append(c)
    return PolyStage(name, np.concatenate(breaks, axis=1), np.concatenate(coeffs, axis=1))
