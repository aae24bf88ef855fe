"""The README's main job: plan a built-in show, certify it, draw it, and fly it through MAVSDK with
simulated PX4-like drones in another process, ending with a flight report."""

from __future__ import annotations

import time
from pathlib import Path

from gcs.files import atomic_path
from gcs.preview import hold_snapshots, render_formations, render_show
from planner import showfile
from planner.audit import check_report
from planner.show import plan_show
from planner.spec import load_spec


def compile_ahead() -> None:
    """Write the bytecode of dls's own modules once, so every later command starts without
    compiling them (where PYTHONDONTWRITEBYTECODE is set, Python would otherwise do it each run)."""
    import compileall

    root = Path(__file__).resolve().parent.parent
    for package in ("gcs", "planner", "fleet"):
        try:
            compileall.compile_dir(root / package, quiet=2)
        except OSError:  # a read-only install: nothing to gain
            return


def run_demo(spec_path: Path, out_dir: Path, fly: bool = True) -> int:
    out_dir = Path(out_dir)
    compile_ahead()
    spec = load_spec(spec_path)
    t0 = time.perf_counter()
    show = plan_show(spec)
    elapsed = time.perf_counter() - t0
    with atomic_path(out_dir / "show.dls") as tmp:
        tmp.write_bytes(showfile.dumps(show))
    report = check_report(show)
    print(f"{show.name}: {show.drones} drones, {show.duration_s:.1f} s show, planned and certified in {elapsed:.2f} s")
    print(
        f"  min separation {report['min_separation_m']:.2f} m (limit {report['separation_limit_m']:g} m), "
        f"max speed {report['max_speed_xy_mps']:.2f}/{report['max_speed_z_mps']:.2f} m/s (xy/z), "
        f"max accel {report['max_accel_mps2']:.2f} m/s^2, max jerk {report['max_jerk_mps3']:.2f} m/s^3, "
        f"{len(report['violations'])} violations"
    )
    formations = render_formations(hold_snapshots(show), out_dir / "formations.png", title=show.name)
    paths = render_show(show, out_dir / "show.png")
    print(f"show file: {out_dir / 'show.dls'}")
    print(f"pictures: {formations} {paths}")
    if report["violations"]:
        return 1
    if fly:
        from gcs.fly import fly_show

        print(f"flying {show.drones} simulated drones through MAVSDK ({show.duration_s:.0f} s show)...", flush=True)
        return fly_show(show, out_dir / "show.dls", out_dir, urls=[], sim=True)
    return 0
