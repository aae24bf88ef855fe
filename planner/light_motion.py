"""Lights that move through a formation while it is shown: a wave of a second colour travelling
along one of the formation's own axes, keyed to the formation's own time.

Each drone's share of the wave comes from its goal point in the formation (so the pattern moves
with a moving formation), ``(1 + cos(2 pi (s / wavelength - t / period))) / 2``, faded in over the
first period and out over the last so the hold starts and ends on the formation's own colours.
Keys every ``KEY_S`` (the show's lights fade linearly between keys).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}
KEY_S = 0.1


@dataclass(frozen=True)
class LightWave:
    color_rgb: tuple[int, int, int]
    axis: str = "x"
    wavelength_m: float = 10.0
    period_s: float = 2.0


def wave_keys(
    wave: LightWave, goals_m: np.ndarray, base_rgb: np.ndarray, hold_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Key times (from the hold's start) and colours (K, N, 3) of the drones flying ``goals_m``
    (N, 3) whose own colours are ``base_rgb`` (N, 3)."""
    t = np.linspace(0.0, hold_s, max(2, int(np.ceil(hold_s / KEY_S)) + 1))
    s = goals_m[:, AXES[wave.axis]] - goals_m[:, AXES[wave.axis]].min()
    phase = 2 * np.pi * (s[None, :] / wave.wavelength_m - t[:, None] / wave.period_s)
    envelope = np.clip(np.minimum(t, hold_s - t) / wave.period_s, 0.0, 1.0)[:, None]
    share = (envelope * (1.0 + np.cos(phase)) / 2.0)[..., None]
    colors = (1.0 - share) * base_rgb[None].astype(float) + share * np.asarray(wave.color_rgb, float)
    return t, np.rint(colors).astype(np.uint8)
