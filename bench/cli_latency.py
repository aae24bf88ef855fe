"""How long the command line takes, end to end, as a user sees it: fresh processes, median of N.

    .venv/bin/python bench/cli_latency.py [--json] [--repeat N] [--code DIR]

Each command runs in a new Python process (imports, numba's cache, the work and the file written
included). ``--code DIR`` (repeatable) times other checkouts of the project with this same environment (e.g.
a ``git worktree`` of an older commit), interleaved, so versions are compared in one run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHOWS = ROOT / "configs" / "shows"
#: Goals of the command line, seconds end to end (the paper's planning alone: car 1.58 s, picture 5.12 s).
GOALS = {"dls --help": 0.3, "plan letters": 1.0, "plan car": 1.5, "plan picture": 2.5}


def commands(out: Path) -> dict[str, list[str]]:
    show = out / "letters.dls"
    return {
        "dls --help": ["--help"],
        "plan letters": ["plan", str(SHOWS / "letters.toml"), "-o", str(show)],
        "plan butterfly": ["plan", str(SHOWS / "butterfly.toml"), "-o", str(out / "butterfly.dls")],
        "plan car": ["plan", str(SHOWS / "car.toml"), "-o", str(out / "car.dls")],
        "plan picture": ["plan", str(SHOWS / "picture.toml"), "-o", str(out / "picture.dls")],
        "check letters": ["check", str(show)],
        "export letters skyc": ["export", str(show), "--format", "skyc", "-o", str(out / "letters.skyc")],
        "check car": ["check", str(out / "car.dls")],
    }


def time_once(argv: list[str], code: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(code))  # and run from there: `-m` puts the cwd first
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "gcs.cli", *argv], env=env, cwd=code, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"dls {' '.join(argv)} failed ({done.returncode}): {done.stderr.strip()}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--code", type=Path, action="append", help="checkout whose code is timed (repeat to compare; default: this one)"
    )
    args = parser.parse_args()
    codes = [c.resolve() for c in args.code or [ROOT]]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cmds = commands(Path(tmp))
        for code in codes:  # warm numba's cache and the OS's file cache once
            for argv in cmds.values():
                time_once(argv, code)
        for name, argv in cmds.items():
            runs = {code: [] for code in codes}
            for _ in range(args.repeat):  # interleaved, so the machine's moods fall on every version alike
                for code in codes:
                    runs[code].append(time_once(argv, code))
            for code in codes:
                rows.append(
                    {
                        "command": name,
                        "code": str(code),
                        "median_s": round(statistics.median(runs[code]), 3),
                        "best_s": round(min(runs[code]), 3),
                        "goal_s": GOALS.get(name),
                    }
                )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'command':<22} {'code':<24} {'median s':>9} {'best s':>8} {'goal s':>7}")
    for r in rows:
        goal = f"{r['goal_s']:.1f}" if r["goal_s"] else "-"
        print(f"{r['command']:<22} {r['code'][-24:]:<24} {r['median_s']:>9.2f} {r['best_s']:>8.2f} {goal:>7}")


if __name__ == "__main__":
    main()
