"""Pictures of formations: drones as glowing dots on a night sky, audience view and top view."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gcs.files import atomic_path
from planner.formation import Formation
from planner.sampling import min_spacing

SKY = "#05070f"
GROUND = "#8fa3bf"


def pyplot():
    """matplotlib's pyplot on its file-only backend, loaded by the first picture drawn: a command
    that draws nothing yet (`dls fly` up to its report, or refusing its input) does not wait the
    half second it takes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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


def render_formations(formations: Sequence[Formation], target: Path, title: str = "", side: bool = False) -> Path:
    """One row per formation: what the audience sees (x-z), the view from above (x-y) and,
    with ``side``, from the side (y-z)."""
    rows = len(formations)
    cols = 3 if side else 2
    plt = pyplot()
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(11 + 4 * side, 4.6 * rows),
        facecolor=SKY,
        squeeze=False,
        gridspec_kw={"width_ratios": [1.6, 1, 1][:cols]},
    )
    for row, f in zip(axes, formations):
        front, top = row[0], row[1]
        if side:
            p, dot = f.points_m, _dot_size(f.points_m)
            _glow(row[2], p[:, 1], p[:, 2], f.colors_rgb, dot)
            _style(row[2], "side view (audience at left)", "y [m]", "z [m]")
        p, dot = f.points_m, _dot_size(f.points_m)
        _glow(front, p[:, 0], p[:, 2], f.colors_rgb, dot)
        front.axhline(0.0, color="#2a3347", linewidth=1)
        lit = int((f.colors_rgb.max(axis=1) > 0).sum())
        count = f"{len(f)} drones" if lit == len(f) else f"{lit} of {len(f)} drones lit"
        _style(front, f"{f.name} — {count}, min spacing {f.min_spacing_m:.2f} m (audience view)", "x [m]", "z [m]")
        _glow(top, p[:, 0], p[:, 1], f.colors_rgb, dot)
        _style(top, "top view (audience at bottom)", "x [m]", "y [m]")
    if title:
        fig.suptitle(title, color="white", fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / (4.6 * rows)) if title else None)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=110, facecolor=SKY, format="png")
    plt.close(fig)
    return Path(target)


def hold_snapshots(show) -> list[Formation]:
    """What the audience sees in the middle of each formation: every drone, lit or dark."""
    return [snapshot(show, name, t) for name, t in still_moments(show)]


def timeline(show, rate_hz: float = 4.0) -> dict[str, np.ndarray]:
    """Sampled curves for the charts: closest pair, fastest drone, drones lit."""
    from rich.progress import track

    times = np.arange(0.0, show.duration_s + 1e-9, 1.0 / rate_hz)
    closest, speed, lit = (np.empty(len(times)) for _ in range(3))
    for k, t in track(list(enumerate(times)), description="charts", transient=True):
        pos = show.trajectory.evaluate(t)
        closest[k] = min_spacing(pos)
        speed[k] = np.linalg.norm(show.trajectory.evaluate(t, 1), axis=1).max()
        lit[k] = (show.lights.evaluate(t).max(axis=1) > 0).sum()
    return {"t_s": times, "closest_m": closest, "speed_mps": speed, "lit": lit}


def render_show(show, target: Path) -> Path:
    """Paths in audience and top views, and validation charts over time."""
    plt = pyplot()
    fig = plt.figure(figsize=(13, 9), facecolor=SKY)
    grid = fig.add_gridspec(2, 2, height_ratios=[1.4, 1])
    front, top = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
    chart = fig.add_subplot(grid[1, :])
    times = np.linspace(0.0, show.duration_s, 600)
    tracks = show.trajectory.sample(times)
    colors = np.stack([show.lights.evaluate(t) for t in times]).astype(float) / 255.0
    step = max(1, show.drones // 400)
    for i in range(0, show.drones, step):
        lit = colors[:, i].max(axis=1) > 0
        front.plot(tracks[:, i, 0], tracks[:, i, 2], color="#3a4660", linewidth=0.4, alpha=0.6)
        top.plot(tracks[:, i, 0], tracks[:, i, 1], color="#3a4660", linewidth=0.4, alpha=0.6)
        front.scatter(tracks[lit, i, 0], tracks[lit, i, 2], s=1.5, c=colors[lit, i], linewidths=0)
        top.scatter(tracks[lit, i, 0], tracks[lit, i, 1], s=1.5, c=colors[lit, i], linewidths=0)
    _style(front, f"{show.name}: paths, audience view", "x [m]", "z [m]")
    _style(top, "paths, top view", "x [m]", "y [m]")
    curves = timeline(show)
    chart.set_facecolor(SKY)
    chart.plot(curves["t_s"], curves["closest_m"], color="#7fd1ff", label="closest pair [m] (4 Hz samples)")
    chart.axhline(
        show.limits.min_separation_m,
        color="#ff5050",
        linestyle="--",
        linewidth=1,
        label=f"separation limit {show.limits.min_separation_m:g} m",
    )
    chart.plot(curves["t_s"], curves["speed_mps"], color="#ffd060", label="fastest drone [m/s]")
    chart.set_ylim(0, max(6.0, float(np.percentile(curves["closest_m"], 90)) * 1.2))
    lit_axis = chart.twinx()
    lit_axis.plot(curves["t_s"], curves["lit"], color="#80ff90", alpha=0.7, label="drones lit")
    lit_axis.tick_params(colors=GROUND, labelsize=8)
    lit_axis.set_ylabel("drones lit", color=GROUND)
    for phase in show.phases:
        if phase.kind == "hold":
            chart.axvspan(phase.start_s, phase.end_s, color="#1b2740", alpha=0.8)
    sep = show.separation
    chart.set_title(
        f"certified minimum {sep.min_distance_m:.2f} m (drones {sep.pair[0]}, {sep.pair[1]} at {sep.time_s:.1f} s); "
        f"holds shaded",
        color="white",
        fontsize=10,
    )
    chart.set_xlabel("show time [s]", color=GROUND)
    chart.tick_params(colors=GROUND, labelsize=8)
    handles = chart.get_legend_handles_labels()
    extra = lit_axis.get_legend_handles_labels()
    chart.legend(  # below the chart, where it covers no line
        handles[0] + extra[0],
        handles[1] + extra[1],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.14),
        ncol=4,
        fontsize=8,
        frameon=False,
        labelcolor="white",
    )
    fig.tight_layout()
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=100, facecolor=SKY, format="png")
    plt.close(fig)
    return Path(target)


def still_moments(show, rate_hz: float = 2.0) -> list[tuple[str, float]]:
    """(name, time) of each formation: the holds of a planned show, or, for shows made elsewhere,
    the middle of each stretch of at least a second where every airborne drone is nearly still."""
    holds = [(p.name, 0.5 * (p.start_s + p.end_s)) for p in show.phases if p.kind == "hold"]
    if holds:
        return holds
    times = np.arange(0.0, show.duration_s, 1.0 / rate_hz)
    still = np.array(
        [
            (np.linalg.norm(show.trajectory.evaluate(t, 1), axis=1).max() < 0.2)
            and (show.trajectory.evaluate(t)[:, 2] > 1.0).all()
            for t in times
        ]
    )
    out, k = [], 0
    while k < len(times):
        if still[k]:
            j = k
            while j + 1 < len(times) and still[j + 1]:
                j += 1
            if times[j] - times[k] >= 1.0:
                out.append((f"formation {len(out) + 1}", 0.5 * (times[k] + times[j])))
            k = j + 1
        else:
            k += 1
    return out or [(f"t = {f * show.duration_s:.0f} s", f * show.duration_s) for f in (0.25, 0.5, 0.75)]


def snapshot(show, name: str, t: float) -> Formation:
    from planner.sampling import min_spacing

    pos, rgb = show.trajectory.evaluate(t), show.lights.evaluate(t)
    lit = rgb.max(axis=1) > 0
    return Formation(name, pos, rgb, min_spacing(pos[lit]) if lit.sum() > 1 else float("inf"))


def render_animation(show, target: Path, seconds: float = 12.0, fps: int = 12, width_px: int = 640) -> Path:
    """An animated GIF of the whole show as the audience sees it, sped up to ``seconds``.

    Drawn with Pillow directly (a halo and a core per lit drone): matplotlib's animation writer
    took 18 s for a 20-drone show."""
    from PIL import Image, ImageDraw
    from rich.progress import Progress

    frames = max(2, int(seconds * fps))
    times = np.linspace(0.0, show.duration_s, frames)
    probe = show.trajectory.sample(times[:: max(1, frames // 24)])
    lo, hi = probe.min(axis=(0, 1)), probe.max(axis=(0, 1))
    span_x, span_z = max(hi[0] - lo[0], 1.0) + 10, max(hi[2], 1.0) + 6
    scale = float(width_px / span_x)
    height_px = int(span_z * scale) + 24
    sky = tuple(int(SKY[k : k + 2], 16) for k in (1, 3, 5))
    images = []
    with Progress(transient=True) as progress:
        task = progress.add_task("animation", total=frames)
        for t in times:
            pos, rgb = show.trajectory.evaluate(t), show.lights.evaluate(t)
            lit = rgb.max(axis=1) > 4
            px = (pos[:, 0] - lo[0] + 5) * scale
            pz = height_px - 12 - pos[:, 2] * scale
            frame = Image.new("RGB", (width_px, height_px), sky)
            draw = ImageDraw.Draw(frame)
            r = float(max(2.0, 0.6 * scale))
            for x, z, c in zip(px[lit], pz[lit], rgb[lit]):
                draw.ellipse([x - 2 * r, z - 2 * r, x + 2 * r, z + 2 * r], fill=tuple(int(v * 0.35) for v in c))
            for x, z, c in zip(px[lit], pz[lit], rgb[lit]):
                draw.ellipse(
                    [x - r / 2, z - r / 2, x + r / 2, z + r / 2], fill=tuple(int(min(255, v * 0.6 + 100)) for v in c)
                )
            draw.line([0, height_px - 12, width_px, height_px - 12], fill=(42, 51, 71))
            draw.text((6, 4), f"{show.name}   t = {t:6.1f} s", fill=(143, 163, 191))
            images.append(frame.quantize(colors=64, method=Image.Quantize.FASTOCTREE))
            progress.advance(task)
    with atomic_path(target) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return Path(target)


def render_preview(show, out_dir: Path, gif: bool = True) -> list[Path]:
    """Everything ``dls preview`` draws: one PNG per formation, paths and charts, an animation."""
    out_dir = Path(out_dir)
    written = []
    for k, (name, t) in enumerate(still_moments(show), start=1):
        safe = "".join(ch if ch.isalnum() else "-" for ch in name).strip("-") or "formation"
        written.append(
            render_formations(
                [snapshot(show, name, t)], out_dir / f"formation-{k:02d}-{safe}.png", title=show.name, side=True
            )
        )
    written.append(render_show(show, out_dir / "show.png"))
    if gif:
        written.append(render_animation(show, out_dir / "show.gif"))
    return written
