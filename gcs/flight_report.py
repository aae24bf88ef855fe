"""The flight report: planned against flown tracks, tracking error, separation flown, start skew."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleet.lights import FRAME_S, TOLERANCE_LEVELS, colour_summary, max_per_second
from fleet.show_runner import FlightRecord
from gcs.files import atomic_path
from gcs.preview import GROUND, SKY, _style, pyplot


def summary(record: FlightRecord, show) -> dict:
    err = record.tracking_error()
    intervals = [np.diff(v) for v in record.send_times.values() if len(v) > 2]
    gaps = np.concatenate(intervals) if intervals else np.zeros(1)
    return {
        "drones": record.drones_flown(),
        "tracking_rms_m": {"max": float(np.nanmax(err)), "mean": float(np.nanmean(err))},
        "min_flown_separation_m": record.min_flown_separation(),
        "planned_min_separation_m": show.separation.min_distance_m,
        "start_skew_s": max(record.start_skew_s.values(), default=0.0),
        "setpoint_rate_hz": float(1.0 / np.median(gaps)) if len(gaps) else 0.0,
        "setpoint_interval_p99_s": float(np.percentile(gaps, 99)),
        "led_messages": record.leds_sent,
        "light_commands_max_per_s": max((max_per_second(t) for t in record.light_times.values()), default=0),
        "lights_deferred_ticks": record.lights_deferred,
        "colours": colour_summary(record.colours),
        "alerts": [a.as_dict() for a in record.alerts[:50]],
        "alert_count": len(record.alerts),
        "events": record.events,
        "end_positions_m": np.round(record.flown_m[-1], 2).tolist() if record.flown_m else [],
        "end_ground_spacing_m": _ground_spacing(record.flown_m[-1]) if record.flown_m else float("nan"),
        "touchdown_error_m": _touchdown_error(record),
        "lost_drones": {str(sysid): round(t, 1) for sysid, t in sorted(record.lost.items())},
    }


def _on_ground(pos: np.ndarray) -> np.ndarray:
    """Which drones stand within 0.5 m of the ground (known positions only)."""
    return np.isfinite(pos).all(axis=1) & (pos[:, 2] < 0.5)


def _touchdown_error(record: FlightRecord) -> float:
    """The largest horizontal distance, among drones that ended on the ground, between where each
    stands and where the plan put it at the end (its slot)."""
    if not record.flown_m:
        return float("nan")
    planned, flown = record.planned_m[-1], record.flown_m[-1]
    down = _on_ground(flown) & np.isfinite(planned).all(axis=1)
    return float(np.linalg.norm(flown[down, :2] - planned[down, :2], axis=1).max()) if down.any() else float("nan")


def _ground_spacing(pos: np.ndarray) -> float:
    """The closest pair's horizontal distance among drones within 0.5 m of the ground."""
    from scipy.spatial.distance import pdist

    down = pos[_on_ground(pos)]
    return float(pdist(down[:, :2]).min()) if len(down) > 1 else float("nan")


def _saved(fig, target: Path) -> Path:
    """The figure as a PNG at ``target``, written whole or not at all."""
    fig.tight_layout()
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=100, facecolor=SKY, format="png")
    pyplot().close(fig)
    return Path(target)


def _named(sysids: list[str], most: int = 8) -> str:
    """Drones for a title: their numbers, or how many when they would not fit."""
    return f"drones {', '.join(sysids)}" if len(sysids) <= most else f"{len(sysids)} drones"


def render_report(record: FlightRecord, show, target: Path) -> Path:
    planned, flown = np.stack(record.planned_m), np.stack(record.flown_m)
    err = record.tracking_error()
    fig = pyplot().figure(figsize=(13, 8), facecolor=SKY)
    grid = fig.add_gridspec(2, 2, height_ratios=[1.5, 1])
    front, top, bars = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, :])
    for j in range(planned.shape[1]):
        front.plot(planned[:, j, 0], planned[:, j, 2], color="#3a4660", linewidth=1.2)
        front.plot(flown[:, j, 0], flown[:, j, 2], color="#7fd1ff", linewidth=0.6)
        top.plot(planned[:, j, 0], planned[:, j, 1], color="#3a4660", linewidth=1.2)
        top.plot(flown[:, j, 0], flown[:, j, 1], color="#7fd1ff", linewidth=0.6)
    s = summary(record, show)
    _style(front, f"{show.name}: planned (grey) and flown (blue), audience view", "x [m]", "z [m]")
    _style(top, "top view", "x [m]", "y [m]")
    bars.set_facecolor(SKY)
    lost_slots = {record.slot_of_drone.get(sysid) for sysid in record.lost}
    colors = ["#ff5050" if j in lost_slots else "#ffd060" for j in range(len(err))]
    bars.bar(np.arange(len(err)), np.nan_to_num(err), color=colors)
    for j in sorted(x for x in lost_slots if x is not None):
        bars.annotate("lost", (j, 0), color="#ff5050", fontsize=7, ha="center", va="bottom")
    bars.set_xlabel(f"show slot (past {show.drones}: spares)" if len(err) > show.drones else "show slot", color=GROUND)
    bars.set_ylabel("tracking error RMS [m]", color=GROUND)
    bars.tick_params(colors=GROUND, labelsize=8)
    bars.set_title(
        f"RMS tracking error (max {s['tracking_rms_m']['max']:.2f} m); min flown separation "
        f"{s['min_flown_separation_m']:.2f} m; start skew {s['start_skew_s'] * 1000:.0f} ms; "
        f"setpoints {s['setpoint_rate_hz']:.1f} Hz (p99 interval {s['setpoint_interval_p99_s'] * 1000:.0f} ms)"
        + (f"; links lost: {_named(list(s['lost_drones']))} (red)" if s["lost_drones"] else ""),
        color="white",
        fontsize=9,
    )
    return _saved(fig, target)


#: Drones drawn on the colour timeline (the worst first).
TIMELINE_DRONES = 12


def render_colours(record: FlightRecord, show, target: Path) -> Path | None:
    """The colour timeline: per drone (worst agreement first) the planned colour above the flown
    one, as PX4's outputs showed it, and where they disagree."""
    traces = {k: c for k, c in record.colours.items() if np.isfinite(c.error_levels).any()}
    if not traces:
        return None
    order = sorted(traces, key=lambda k: (traces[k].share_within(), k))[:TIMELINE_DRONES]
    fig, ax = pyplot().subplots(figsize=(13, 1.0 + 0.55 * len(order)), facecolor=SKY)
    ax.set_facecolor(SKY)
    for n, sysid in enumerate(order):
        c = traces[sysid]
        judged = np.isfinite(c.error_levels)
        t = c.t_s[judged]
        edges = np.concatenate([t, [t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.1)]])
        y = len(order) - 1 - n
        for row, rgb in ((y + 0.52, c.planned_rgb[judged]), (y + 0.1, c.flown_rgb[judged])):
            ax.imshow(
                (np.clip(rgb, 0, 255) / 255.0)[None],
                extent=(edges[0], edges[-1], row, row + 0.38),
                aspect="auto",
                interpolation="nearest",
            )
        bad = t[c.error_levels[judged] > TOLERANCE_LEVELS]
        ax.plot(bad, np.full(len(bad), y + 0.5), "|", color="#ff5050", markersize=14)
        ax.text(
            edges[0] - 0.5,
            y + 0.5,
            f"drone {sysid}  {100 * c.share_within():.1f} %",
            color=GROUND,
            ha="right",
            va="center",
            fontsize=8,
        )
    first = min(traces[k].t_s[np.isfinite(traces[k].error_levels)][0] for k in order)
    last = max(traces[k].t_s[np.isfinite(traces[k].error_levels)][-1] for k in order)
    ax.set_xlim(first - 12, last + 1)
    ax.set_ylim(0, len(order))
    ax.set_yticks([])
    ax.set_xlabel("show time [s]", color=GROUND)
    ax.tick_params(colors=GROUND, labelsize=8)
    s = colour_summary(record.colours)
    ax.set_title(
        f"{show.name}: planned (upper) and flown (lower) colours; {100 * s['share_within']:.2f} % of "
        f"{s['samples']} samples within {TOLERANCE_LEVELS}/255 of the plan after one frame "
        f"({FRAME_S * 1000:.0f} ms); red ticks: samples outside",
        color="white",
        fontsize=9,
    )
    return _saved(fig, target)
