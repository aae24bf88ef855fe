"""Pictures of formations: drones as glowing dots on a night sky, audience view and top view."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs.files import atomic_path  # noqa: E402
from planner.formation import Formation  # noqa: E402

SKY = "#05070f"
GROUND = "#8fa3bf"


def _glow(ax, x: np.ndarray, y: np.ndarray, rgb: np.ndarray, dot: float) -> None:
    colors = rgb.astype(float) / 255.0
    lit = colors.max(axis=1) > 0.02
    ax.scatter(x[lit], y[lit], s=dot * 9, c=colors[lit], alpha=0.12, linewidths=0)
    ax.scatter(x[lit], y[lit], s=dot * 3, c=colors[lit], alpha=0.3, linewidths=0)
    ax.scatter(x[lit], y[lit], s=dot, c=np.clip(colors[lit] * 0.6 + 0.4, 0, 1), linewidths=0)
    if (~lit).any():
        ax.scatter(x[~lit], y[~lit], s=dot, facecolors="none", edgecolors="#303848", linewidths=0.5)


def _style(ax, title: str, xlabel: str, ylabel: str) -> None:
    ax.set_facecolor(SKY)
    ax.set_title(title, color="white", fontsize=10)
    ax.set_xlabel(xlabel, color=GROUND)
    ax.set_ylabel(ylabel, color=GROUND)
    ax.tick_params(colors=GROUND, labelsize=8)
    for spine in ax.spines.values():
        spine.set_color("#1c2333")
    ax.set_aspect("equal", adjustable="datalim")


def _dot_size(points: np.ndarray, fig_inches: float = 5.0) -> float:
    per_inch = len(points) ** 0.5 / fig_inches
    return float(np.clip(260.0 / max(per_inch, 1.0) ** 2, 2.0, 120.0))


def render_formations(formations: Sequence[Formation], target: Path, title: str = "") -> Path:
    """One row per formation: what the audience sees (x-z) and the view from above (x-y)."""
    rows = len(formations)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 4.6 * rows), facecolor=SKY, squeeze=False,
                             gridspec_kw={"width_ratios": [1.6, 1]})
    for (front, top), f in zip(axes, formations):
        p, dot = f.points_m, _dot_size(f.points_m)
        _glow(front, p[:, 0], p[:, 2], f.colors_rgb, dot)
        front.axhline(0.0, color="#2a3347", linewidth=1)
        _style(front, f"{f.name} — {len(f)} drones, min spacing {f.min_spacing_m:.2f} m (audience view)", "x [m]", "z [m]")
        _glow(top, p[:, 0], p[:, 1], f.colors_rgb, dot)
        _style(top, "top view (audience at bottom)", "x [m]", "y [m]")
    if title:
        fig.suptitle(title, color="white", fontsize=13)
    fig.tight_layout()
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=110, facecolor=SKY, format="png")
    plt.close(fig)
    return Path(target)
