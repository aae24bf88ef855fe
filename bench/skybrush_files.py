"""Skybrush .skyc files written and read back: the seven paper shows and the real 20-drone demo.

    .venv/bin/python bench/skybrush_files.py [--json] [--only NAME ...]

For each show: the largest position and colour difference at 50 Hz between the show and the file
read back (the demo: imported, written, imported again), the file's own exact speed, acceleration
and jerk maxima against the show's limits, the largest velocity and acceleration jump where
segments meet, keypoint times off the millisecond, libskybrush's earliest takeoff proposal, and
the time to write the file.
"""

from __future__ import annotations

import argparse
import io
import json
import time
import zipfile
from pathlib import Path

import numpy as np

from planner import keypoints, skybrush
from planner.show import plan_show
from planner.spec import load_spec
from planner.trajectory import as_poly

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT.parent / "shared" / "data" / "skybrush" / "demo-20-drones.skyc"
PAPER = ("numbers", "letters", "shapes", "butterfly", "worldcup", "car", "picture")


def _difference(a, b, dt: float = 0.02) -> tuple[float, int]:
    """Largest position (m) and colour (0-255) difference between two shows, sampled every ``dt``."""
    ts = np.arange(0.0, min(a.duration_s, b.duration_s), dt)
    pa, pb = as_poly(a.trajectory), as_poly(b.trajectory)
    worst = 0.0
    for first in range(0, a.drones, 64):
        drones = np.arange(first, min(a.drones, first + 64))
        d, t = np.repeat(drones, len(ts)), np.tile(ts, len(drones))
        worst = max(worst, float(np.abs(pa.at(d, t) - pb.at(d, t)).max()))
    colour = max(int(np.abs(a.lights.evaluate(t).astype(int) - b.lights.evaluate(t).astype(int)).max()) for t in ts)
    return worst, colour


def run(name: str) -> dict:
    if name == "demo":
        show = skybrush.read_skyc(DEMO.read_bytes(), DEMO.name)
    else:
        show = plan_show(load_spec(ROOT / "configs" / "shows" / f"{name}.toml"))
    t0 = time.perf_counter()
    data = skybrush.write_skyc(show)
    write_s = time.perf_counter() - t0
    back = skybrush.read_skyc(data, f"{name}.skyc")
    pos_m, colour = _difference(show, back)
    keys = keypoints.fit(show.trajectory, show.limits)
    dv, da = keypoints.join_breaks(keys)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        doc = json.loads(z.read("show.json"))
    times = np.array([p[0] for d in doc["swarm"]["drones"] for p in d["settings"]["trajectory"]["points"]])
    m, lim = back.kinematics.maxima(), show.limits
    return {
        "show": name,
        "drones": show.drones,
        "max_position_diff_mm": round(pos_m * 1000, 3),
        "max_colour_diff": colour,
        "v_xy_over_limit": round(m["max_speed_xy_mps"] / lim.v_xy_mps, 4),
        "v_z_over_limit": round(m["max_speed_z_mps"] / lim.v_z_mps, 4),
        "a_over_limit": round(m["max_accel_mps2"] / lim.a_mps2, 6),
        "j_over_limit": round(m["max_jerk_mps3"] / lim.j_mps3, 6),
        "source_a_over_limit": round(show.kinematics.maxima()["max_accel_mps2"] / lim.a_mps2, 6),
        "join_dv_mps": round(float(dv.max()), 4),
        "join_da_mps2": round(float(da.max()), 4),
        "times_off_ms": int((np.abs(times * 1000 - np.rint(times * 1000)) > 1e-6).sum()),
        "firmware_takeoff_min_s": round(float(skybrush.firmware_takeoff_s(keys).min()), 3),
        "file_kb": len(data) // 1024,
        "write_s": round(write_s, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--only", nargs="+", choices=(*PAPER, "demo"))
    args = ap.parse_args()
    rows = [run(name) for name in (args.only or (*PAPER, "demo"))]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(
        "| show | drones | pos diff mm | colour diff | v_xy | v_z | a | j | joins dv m/s, da m/s² | off-ms | takeoff s | kB | write s |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|")
    for r in rows:
        note = "" if r["show"] != "demo" else f" (source a {r['source_a_over_limit']:.0f}x)"
        print(
            f"| {r['show']} | {r['drones']} | {r['max_position_diff_mm']:.2f} | {r['max_colour_diff']} | "
            f"{r['v_xy_over_limit']:.4f} | {r['v_z_over_limit']:.4f} | {r['a_over_limit']:.4f}{note} | "
            f"{r['j_over_limit']:.4f} | {r['join_dv_mps']:.4f}, {r['join_da_mps2']:.3f} | {r['times_off_ms']} | "
            f"{r['firmware_takeoff_min_s']:.2f} | {r['file_kb']} | {r['write_s']:.2f} |"
        )


if __name__ == "__main__":
    main()
