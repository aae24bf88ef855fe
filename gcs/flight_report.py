"""The flight report: planned against flown tracks, tracking error, separation flown, start skew."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fleet.show_runner import FlightRecord  # noqa: E402
from gcs.files import atomic_path  # noqa: E402
from gcs.preview import GROUND, SKY, _style  # noqa: E402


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


def render_report(record: FlightRecord, show, target: Path) -> Path:
    planned, flown = np.stack(record.planned_m), np.stack(record.flown_m)
    err = record.tracking_error()
    fig = plt.figure(figsize=(13, 8), facecolor=SKY)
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
        + (f"; links lost: drones {', '.join(s['lost_drones'])} (red)" if s["lost_drones"] else ""),
        color="white",
        fontsize=9,
    )
    fig.tight_layout()
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=100, facecolor=SKY, format="png")
    plt.close(fig)
    return Path(target)
