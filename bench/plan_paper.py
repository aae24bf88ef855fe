"""The seven paper scenarios, each planned and certified, beside the paper's execution times, and our
moving specs (a formation that turns while it is shown).

    .venv/bin/python bench/plan_paper.py [--json] [--repeat N]

Planning time is assignment + trajectories + certificate (best of N runs). Making the formations
from content is timed apart: the paper's "auxiliary software" did that outside its figures.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from planner.formation import make_formation
from planner.profiling import Stopwatch
from planner.show import plan_show
from planner.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
#: UATG paper, table of results: drones, transitions, algorithm execution time [s].
PAPER = {
    "numbers": (16, 3, 0.3885),
    "letters": (16, 4, 0.3440),
    "shapes": (43, 2, 0.4913),
    "butterfly": (66, 1, 0.1373),
    "worldcup": (389, 1, 0.1896),
    "car": (1008, 1, 1.5795),
    "picture": (1588, 1, 5.1196),
}
#: Our moving specs (planner/motion.py): no paper figure to compare with.
MOVING = ("ring-turning", "car-driving", "ring-sweep", "beat-and-pose")


def run(name: str, repeat: int) -> dict:
    spec = load_spec(ROOT / "configs" / "shows" / f"{name}.toml")
    t0 = time.perf_counter()
    formations = {step.formation: make_formation(step.formation, spec.base_dir) for step in spec.steps}
    formation_s = time.perf_counter() - t0
    import planner.show as show_module

    real = show_module.make_formation
    show_module.make_formation = lambda f, base: formations[f]  # time planning alone
    try:
        best, split, show = float("inf"), {}, None
        for _ in range(repeat):
            watch = Stopwatch()
            t0 = time.perf_counter()
            show = plan_show(spec, watch)
            elapsed = time.perf_counter() - t0
            if elapsed < best:
                best, split = elapsed, dict(watch.seconds)
    finally:
        show_module.make_formation = real
    drones, transitions, paper_s = PAPER.get(name, (show.drones, len(spec.steps), None))
    m = show.kinematics.maxima()
    return {
        "scenario": name,
        "drones": show.drones,
        "formations": len(spec.steps),
        "paper_transitions": transitions,
        "plan_s": round(best, 4),
        "assignment_s": round(split.get("assignment", 0.0), 4),
        "trajectories_s": round(split.get("trajectories", 0.0), 4),
        "certificate_s": round(split.get("certificate", 0.0), 4),
        "formations_s": round(formation_s, 4),
        "paper_s": paper_s,
        "speedup": round(paper_s / best, 1) if paper_s else None,
        "min_separation_m": round(show.separation.min_distance_m, 3),
        "violations": int(len(show.separation.violations)) + len(show.kinematics.violations(show.limits)),
        "repaired": list(show.repaired),
        "show_s": round(show.duration_s, 1),
        **{k: round(v, 2) for k, v in m.items()},
    }


def _or_dash(value, fmt: str) -> str:
    return format(value, fmt) if value is not None else format("-", ">" + fmt.split(".")[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rows = [run(name, args.repeat) for name in (*PAPER, *MOVING)]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    head = (
        f"{'scenario':<10} {'drones':>6} {'plan s':>7} {'assign':>7} {'traj':>6} {'cert':>6} {'paper s':>8} {'x faster':>8} "
        f"{'min sep':>7} {'v_xy':>5} {'v_z':>5} {'a':>5} {'j':>5} {'viol':>4} {'show s':>6} {'formations s':>12}"
    )
    print(head)
    for r in rows:
        print(
            f"{r['scenario']:<10} {r['drones']:>6} {r['plan_s']:>7.3f} {r['assignment_s']:>7.3f} {r['trajectories_s']:>6.3f} "
            f"{r['certificate_s']:>6.3f} {_or_dash(r['paper_s'], '8.3f')} {_or_dash(r['speedup'], '8.1f')} "
            f"{r['min_separation_m']:>7.2f} "
            f"{r['max_speed_xy_mps']:>5.2f} {r['max_speed_z_mps']:>5.2f} {r['max_accel_mps2']:>5.2f} {r['max_jerk_mps3']:>5.2f} "
            f"{r['violations']:>4} {r['show_s']:>6.1f} {r['formations_s']:>12.3f}"
        )


if __name__ == "__main__":
    main()
