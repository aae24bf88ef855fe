"""How long formations take to make: the paper's two largest (picture and car) and friends.

    .venv/bin/python bench/formations.py [--json] [--repeat N]

Prints the best of N wall times per formation; the issue's target is well under a second for the
1,588-drone picture and the 1,008-drone car.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from planner.formation import FormationSpec, make_formation
from planner.placement import Placement
from planner.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent


def cases():
    for name in ("picture", "car", "worldcup", "butterfly"):
        spec = load_spec(ROOT / "configs" / "shows" / f"{name}.toml")
        for step in spec.steps:
            yield f"{name}: {step.formation.label}", step.formation, spec.base_dir
    yield "text HELLO", FormationSpec("text", "HELLO", count=300, placement=Placement(size_m=150.0)), None
    yield (
        "sphere volume",
        FormationSpec("mesh", "sphere", count=500, fill="volume", placement=Placement(size_m=30.0)),
        None,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rows = []
    for label, spec, base in cases():
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            f = make_formation(spec, base)
            best = min(best, time.perf_counter() - t0)
        rows.append(
            {
                "formation": label,
                "drones": len(f),
                "min_spacing_m": round(f.min_spacing_m, 3),
                "seconds": round(best, 3),
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'formation':<28} {'drones':>6} {'min spacing m':>14} {'best s':>8}")
    for r in rows:
        print(f"{r['formation']:<28} {r['drones']:>6} {r['min_spacing_m']:>14.2f} {r['seconds']:>8.3f}")


if __name__ == "__main__":
    main()
