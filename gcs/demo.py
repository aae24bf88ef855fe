"""The README's main job: take a built-in show spec, make its formations and draw them."""

from __future__ import annotations

import time
from pathlib import Path

from gcs.preview import render_formations
from planner.formation import make_formation
from planner.spec import load_spec


def run_demo(spec_path: Path, out_dir: Path) -> int:
    spec = load_spec(spec_path)
    t0 = time.perf_counter()
    formations = [make_formation(step.formation, spec.base_dir) for step in spec.steps]
    elapsed = time.perf_counter() - t0
    for f in formations:
        print(f"  {f.name:<16} {len(f):>5} drones  min spacing {f.min_spacing_m:5.2f} m")
    picture = render_formations(formations, Path(out_dir) / "formations.png", title=spec.name)
    print(f"{spec.name}: {len(formations)} formations for {spec.fleet.drones} drones made in {elapsed:.2f} s")
    print(f"picture: {picture}")
    return 0
