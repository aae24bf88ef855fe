"""The planner at record scale: one transition between random formations, N = 1,000 ... 25,000.

    .venv/bin/python bench/plan_scale.py [--json] [--sizes 1000 2000 ...] [--dense-max 10000] [--no-show]

Each size runs in its own process so peak memory (max RSS) is its own. A transition is the
planner's own `plan_transition` (assignment, trajectories, certificate, repair if needed); the
two formations are random subsets of jittered lattices at the same spacing in two differently
shaped regions. Where it fits, scipy's dense `linear_sum_assignment` solves the same problem and
the gap is ours minus its cost. Then the 16,000-drone show `configs/shows/record.toml` is planned
whole (formations made first and timed apart).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SPACING_M = 2.6  # lattice pitch; with the jitter points are >= 2.2 m apart, above 1.5 m x sqrt(2)
JITTER_M = 0.2


def random_formation(rng: np.random.Generator, n: int, aspect: float, center_m) -> np.ndarray:
    """n points of a jittered lattice, picked at random inside a 2-layer slab of the given aspect."""
    cells = int(n * 1.6 / 2) + 1
    width = int(np.ceil(np.sqrt(cells * aspect)))
    height = int(np.ceil(cells / width))
    grid = np.stack(np.meshgrid(np.arange(width), np.arange(2), np.arange(height), indexing="ij"), -1).reshape(-1, 3)
    pick = grid[rng.choice(len(grid), n, replace=False)] * SPACING_M
    pick = pick - pick.mean(0) + np.asarray(center_m)
    return pick + rng.uniform(-JITTER_M, JITTER_M, pick.shape)


def transition(n: int, dense_max: int) -> dict:
    from planner.limits import Limits
    from planner.profiling import Stopwatch
    from planner.transition import plan_transition

    rng = np.random.default_rng(n)
    start = random_formation(rng, n, 1.0, (0.0, 0.0, 120.0))
    goal = random_formation(rng, n, 3.0, (40.0, 30.0, 140.0))
    limits = Limits(v_xy_mps=6.0, v_z_mps=3.0, a_mps2=3.0, j_mps3=6.0, min_separation_m=1.5)
    watch = Stopwatch()
    t0 = time.perf_counter()
    plan = plan_transition("transition", start, np.ones(n, bool), goal, None, limits, 1.0, watch)
    wall = time.perf_counter() - t0
    cert = plan.assignment.certificate
    row = {
        "drones": n,
        "plan_s": round(wall, 3),
        **{f"{k}_s": round(v, 3) for k, v in watch.seconds.items()},
        "certified_optimal": cert.optimal,
        "worst_reduced_cost_m2": cert.worst_reduced_cost_m2,
        "pairs_covered": cert.pairs,
        "edges_solved": cert.edges,
        "rounds": cert.rounds,
        "cost_m2": plan.assignment.cost_m2,
        "min_separation_m": round(plan.report.min_distance_m, 3),
        "repaired": plan.repaired,
        "peak_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }
    if n <= dense_max:
        from scipy.optimize import linear_sum_assignment
        from scipy.spatial.distance import cdist

        t0 = time.perf_counter()
        cost = cdist(start, goal, "sqeuclidean")
        r, c = linear_sum_assignment(cost)
        row["dense_s"] = round(time.perf_counter() - t0, 3)
        row["gap_m2"] = plan.assignment.cost_m2 - float(cost[r, c].sum())
    return row


def whole_show() -> dict:
    import planner.show as show_module
    from planner.formation import make_formation
    from planner.profiling import Stopwatch
    from planner.spec import load_spec

    spec = load_spec(ROOT / "configs" / "shows" / "record.toml")
    t0 = time.perf_counter()
    formations = {step.formation: make_formation(step.formation, spec.base_dir) for step in spec.steps}
    formations_s = time.perf_counter() - t0
    show_module.make_formation = lambda f, base: formations[f]
    watch = Stopwatch()
    t0 = time.perf_counter()
    show = show_module.plan_show(spec, watch)
    wall = time.perf_counter() - t0
    m = show.kinematics.maxima()
    return {
        "drones": show.drones,
        "plan_s": round(wall, 2),
        **{f"{k}_s": round(v, 2) for k, v in watch.seconds.items()},
        "formations_made_s": round(formations_s, 1),
        "min_separation_m": round(show.separation.min_distance_m, 3),
        "violations": int(len(show.separation.violations)) + len(show.kinematics.violations(show.limits)),
        "repaired": list(show.repaired),
        "show_s": round(show.duration_s, 1),
        "peak_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        **{k: round(v, 2) for k, v in m.items()},
    }


def isolated(fn, *args):
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(fn, args)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 2000, 5000, 10000, 16000, 25000])
    parser.add_argument("--dense-max", type=int, default=5000, help="largest N also solved densely by scipy")
    parser.add_argument("--no-show", action="store_true", help="skip the 16,000-drone whole show")
    args = parser.parse_args()
    isolated(transition, 200, 0)  # compile and cache the solver outside the figures
    rows = [isolated(transition, n, args.dense_max) for n in args.sizes]
    show = None if args.no_show else isolated(whole_show)
    if args.json:
        print(json.dumps({"transitions": rows, "show": show}, indent=2))
        return
    print(
        f"{'drones':>6} {'plan s':>7} {'assign':>7} {'traj':>6} {'cert':>6} {'rounds':>6} {'optimal':>7} {'worst red.':>10} "
        f"{'dense s':>7} {'gap m2':>8} {'min sep':>7} {'peak MiB':>8}"
    )
    for r in rows:
        dense = f"{r['dense_s']:>7.2f} {r['gap_m2']:>8.1e}" if "dense_s" in r else f"{'-':>7} {'-':>8}"
        print(
            f"{r['drones']:>6} {r['plan_s']:>7.2f} {r.get('assignment_s', 0):>7.2f} {r.get('trajectories_s', 0):>6.2f} "
            f"{r.get('certificate_s', 0):>6.2f} {r['rounds']:>6} {str(r['certified_optimal']):>7} {r['worst_reduced_cost_m2']:>10.1e} "
            f"{dense} {r['min_separation_m']:>7.2f} {r['peak_mib']:>8.0f}"
        )
    if show:
        print(
            f"\nwhole show, {show['drones']} drones: planned and certified in {show['plan_s']:.1f} s "
            f"(assignment {show.get('assignment_s', 0):.1f}, trajectories {show.get('trajectories_s', 0):.1f}, "
            f"certificate {show.get('certificate_s', 0):.1f}); formations made apart in {show['formations_made_s']:.0f} s; "
            f"min separation {show['min_separation_m']:.2f} m, {show['violations']} violations, show {show['show_s']:.0f} s, "
            f"peak {show['peak_mib']:.0f} MiB; repaired: {', '.join(show['repaired']) or 'none'}"
        )


if __name__ == "__main__":
    main()
