"""A fault campaign: drones fail mid-show and spares take over, flown in the simulator through MAVSDK.

    .venv/bin/python bench/faults.py [--json] [--show numbers] [--spares 2] [--seeds 3] [--share 0.05]
        [--workers K] [--aloft] [--drones N] [--hold-s S]

Each seed flies the show with spares standing beside the grid; at random moments in the
formations a share of the drones (at least one) fail: a motor (the drone falls), the battery
(PX4's critical-battery failsafe lands it) or the link (silent; PX4's offboard-loss failsafe holds
it), RTK lost (its position then known to 1.78 m and wandering), each through the simulator's
MAV_CMD_INJECT_FAILURE handler (the link as the radio would), or a fly-away (its setpoints drift
off at 1 m/s, as a wrong position feed would move it).
Printed per seed: holes opened (drones taken out of a slot), refilled, those left open too late
for any spare to reach before the formations end (and those opened as they ended), why each open one stayed so, time from the take-out to
the spare joining (median, max), the closest pair of airborne drones that did not fail (the simulator's
true positions at 100 Hz, and by telemetry), drones lost
(that did not fail, yet did not end on the ground disarmed), setpoint interval p99 while spares
flew in, whether the show aborted, the drones PX4's own fence acted on, and the take-outs by
the layer that made them (bubble, predictive fence, link, leaving OFFBOARD). With ``--workers K`` the fleet is sharded over K GCS worker
processes (spares then come from whichever worker holds them). ``--drones`` and ``--hold-s`` re-plan
the show with that many drones and every formation held that long (the paper's shows hold each
formation 2 s, too short for a spare to come in before the next move; shows hold theirs longer).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import sys
import threading
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav

from fleet.shards import ShardedFleet
from fleet.show_runner import Fleet
from fleet.simulated import fleet_for_show
from planner.sampling import min_spacing
from planner.show import plan_show
from planner.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent


def _failure(unit: int, kind: int = mav.FAILURE_TYPE_OFF, instance: int = 0):
    def inject(sim, vehicle) -> None:
        sim._inject(vehicle, unit, kind, instance)
        if unit == mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            vehicle.link_lost = True

    return inject


def _flyaway(sim, vehicle) -> None:
    """Its setpoints drift off at 1 m/s in a random horizontal direction (a wrong position feed)."""
    heading = sim.rng.uniform(0.0, 2 * np.pi)
    vehicle.flyaway_mps, vehicle.flyaway_t0 = np.array([np.cos(heading), np.sin(heading), 0.0]), sim.now()


FAULTS = {
    "motor": _failure(mav.FAILURE_UNIT_SYSTEM_MOTOR, instance=1),
    "battery": _failure(mav.FAILURE_UNIT_SYSTEM_BATTERY),
    "link": _failure(mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL),
    "rtk": _failure(mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_WRONG),  # RTK lost: a plain fix, wandering
    "flyaway": _flyaway,
}
TAKE_OUTS = ("bubble_left", "link_lost", "fence_predicted", "left_offboard")
#: The geofence layers in the order their margins make them act on a drone drifting off: its
#: bubble, then the predictive fence, then PX4's own fence (what the simulated PX4 did).
GEOFENCE_LAYERS = ("bubble_left", "fence_predicted", "px4_fence")


class _TruthSampler:
    """Every drone's true position in the simulator (one shared NED frame), every TRUTH_DT_S."""

    def __init__(self, sim) -> None:
        self.sim, self.samples, self._stop = sim, [], threading.Event()
        self._thread = threading.Thread(target=self._run, name="truth", daemon=True)

    def start(self) -> _TruthSampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        while not self._stop.wait(TRUTH_DT_S):
            with self.sim.lock:
                self.samples.append((self.sim.now(), self.sim.dyn.pos.copy()))

    def closest_airborne(self, failed: set[int]) -> tuple[float, list | None]:
        """The closest two drones that did not fail came while both were more than 0.5 m up, which
        two (system ids) and when (simulator seconds)."""
        keep = np.array([v.index for v in self.sim.vehicles if v.index not in failed])
        ground = self.sim.local_origin[keep, 2]
        best, pair = np.inf, None
        for t, pos in self.samples:
            p = pos[keep]
            up = ground - p[:, 2] > 0.5  # (NED: up is -z)
            if up.sum() < 2:
                continue
            d, a, b = _closest_pair(p[up])
            if d < best:
                rows = keep[up]
                best, pair = d, [self.sim.vehicles[rows[a]].sysid, self.sim.vehicles[rows[b]].sysid, round(t, 1)]
        return best, pair


def _closest_pair(points_m: np.ndarray) -> tuple[float, int, int]:
    """The least distance between two of ``points_m`` (at least two), and their rows."""
    d = np.linalg.norm(points_m[:, None] - points_m[None], axis=2)
    np.fill_diagonal(d, np.inf)
    a, b = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[a, b]), int(a), int(b)


TRUTH_DT_S = 0.01


def campaign(show, spares: int, seed: int, share: float, workers: int | None = None, aloft: bool = False) -> dict:
    rng = random.Random(seed)
    count = max(1, round(share * show.drones))
    victims = rng.sample(range(show.drones), count)
    formations = [p for p in show.phases if p.kind in ("hold", "transition") and p.start_s > 5.0]
    window = (formations[0].start_s, formations[-1].end_s) if formations else (5.0, show.duration_s / 2)
    plan = sorted((rng.uniform(*window), v, rng.choice(sorted(FAULTS))) for v in victims)
    sim, urls = fleet_for_show(show, spares=spares)
    sim.start()
    truth = _TruthSampler(sim).start()
    clocks = {}

    async def main():
        fleet = Fleet(show, urls) if workers is None else ShardedFleet(show, urls, workers=workers)
        fleet.spares_aloft = aloft
        await fleet.connect()
        try:
            await fleet.preflight()
            await fleet.start()
            with sim.lock:  # the show's start on the simulator's clock
                clocks["sim_t0"], clocks["t0"] = sim.now() - (time.monotonic() - fleet.t0), fleet.t0
            task = asyncio.create_task(fleet.stream())
            for at, v, kind in plan:
                await asyncio.sleep(max(0.0, fleet.t0 + at - time.monotonic()))
                with sim.lock:
                    FAULTS[kind](sim, sim.vehicles[v])
            try:  # a show that never ends (held on the plan, say) is a finding, not a hang
                await asyncio.wait_for(asyncio.shield(task), fleet.t0 + show.duration_s + 60.0 - time.monotonic())
            except TimeoutError:
                fleet.record.events.append("bench: the show had not ended 60 s after its end; stopped")
                fleet.abort()
                await task
            await fleet.finish()
        finally:
            await fleet.close()
        return fleet.record

    try:
        record = asyncio.run(main())
    finally:
        truth.stop()
        sim.stop()
    failed = {v + 1 for _, v, _ in plan}
    triggers = _triggers(record, sim, clocks.get("sim_t0", 0.0))
    taken = {}
    for a in record.alerts:
        if a.kind in TAKE_OUTS and a.sysid in failed and a.sysid not in taken:
            taken[a.sysid] = a.t_s
    sent = [a for a in record.alerts if a.kind == "spare_sent"]
    joined = {a.sysid: a.t_s for a in record.alerts if a.kind == "spare_joined"}
    waits = []
    for a in sent:  # each spare answers the take-out just before it was sent
        before = [t for t in taken.values() if t <= a.t_s + 1e-6]
        if a.sysid in joined and before:
            waits.append(joined[a.sysid] - max(before))
    sysids = [s for s in record.slot_of_drone if s not in failed]
    flown = np.stack(record.flown_m)[:, [record.slot_of_drone[s] for s in sysids]]
    spacing = [min_spacing(p[(p[:, 2] > 0.5) & np.isfinite(p).all(axis=1)]) for p in flown]
    closest = min(spacing, default=float("inf"))
    pair = None
    if np.isfinite(closest):  # which two, and when (show time)
        i = int(np.argmin(spacing))
        up = np.flatnonzero((flown[i, :, 2] > 0.5) & np.isfinite(flown[i]).all(axis=1))
        _, a, b = _closest_pair(flown[i, up])
        pair = [sysids[up[a]], sysids[up[b]], round(float(record.t_s[i]), 1)]
    # Why each hole left open stayed so: its refusals, first and last. "Too late" ones were only
    # ever refused for time: no way in that the limits allow before the formations end.
    filled = {int(a.detail.split()[-1]) for a in record.alerts if a.kind == "spare_joined"}
    refusals = {}
    for a in record.alerts:
        if a.kind == "hole_open":
            refusals.setdefault(int(a.detail.split()[1]), []).append(a.detail.split(": ", 1)[1])
    why_open = {s: [w[0], w[-1]] if len(w) > 1 else w for s, w in refusals.items() if s not in filled}
    late = sum(all(_for_time(w) for w in refusals[s]) for s in why_open)
    true_closest, true_pair = truth.closest_airborne({v for _, v, _ in plan})
    t = np.asarray(record.t_s)
    joining = np.zeros(len(t), dtype=bool)
    for a in sent:
        joining |= (t >= a.t_s) & (t <= joined.get(a.sysid, a.t_s))
    sends = [v for v in record.send_times.values() if len(v) > 2]
    gaps = [np.diff(v) for v in sends]
    stalls = sorted(((float(g.max()), float(v[int(g.argmax())])) for v, g in zip(sends, gaps)), reverse=True)
    lost = [
        s.sysid
        for s in sim.vehicles
        if s.sysid not in failed and (sim.dyn.armed[s.index] or sim.dyn.pos[s.index, 2] < -0.5)
    ]
    return {
        "seed": seed,
        # Each fault and the layers that acted on its drone, first to last: [layer, seconds after it].
        "faults": [
            {
                "t_s": round(at, 1),
                "drone": v + 1,
                "kind": kind,
                "triggers": [[k, round(t_s - at, 2)] for k, t_s in triggers.get(v + 1, [])],
            }
            for at, v, kind in plan
        ],
        # Failed drones no layer acted on, of those that failed while the show was on its plan (on a
        # way down the layers stand aside: it is certified from where the drones stopped).
        "undetected": sorted(v + 1 for at, v, _ in plan if v + 1 not in triggers and at < _aborted_at(record.events)),
        # Faulted drones on which the geofence layers acted out of their order (or one skipped).
        "out_of_order": sorted(s for s in failed & set(triggers) if not _in_order(triggers[s])),
        # Drones that did not fail and were taken out all the same: the layers that acted, with when.
        "taken_out_unfailed": {
            str(s): [[k, round(t, 1)] for k, t in w] for s, w in triggers.items() if s not in failed
        },
        "holes": len(taken),
        "refilled": len(joined),
        "too_late": late,  # holes left open that no spare could have reached before the formations end
        # Holes no spare was tried for, nor sent to: opened as the formations ended (or after), or
        # before an abort ended them.
        "at_the_end": max(len(taken) - len(joined) - len(why_open) - len({a.sysid for a in sent} - set(joined)), 0),
        "open_why": {str(k): v for k, v in sorted(why_open.items())},  # the first refusal and the last
        "spares": spares,
        "join_s": {"median": float(np.median(waits)) if waits else None, "max": max(waits, default=None)},
        # The simulator's true positions, 100 times a second (telemetry lags them by its age, up to
        # 0.25 m apart for two drones crossing: the telemetry figure is kept beside it).
        "min_airborne_m": round(true_closest, 2),
        "min_airborne_pair": true_pair,  # [sysid, sysid, seconds after the simulator started]
        "min_airborne_telemetry_m": round(float(closest), 2),
        "min_airborne_telemetry_pair": pair,  # [sysid, sysid, show time s]
        "drones_lost": lost,
        "setpoint_p99_ms": round(float(np.percentile(np.concatenate(gaps), 99)) * 1000, 1) if gaps else None,
        "joining_ticks": int(joining.sum()),
        # The longest wait between two setpoints to one drone, and when it began (show time s).
        "setpoint_max_ms": round(stalls[0][0] * 1000, 1) if stalls else None,
        "setpoint_max_at_s": round(stalls[0][1] - clocks.get("t0", 0.0), 2) if stalls else None,
        "aborted": _aborted_at(record.events) < float("inf"),
        "layers": dict(Counter(a.kind for a in record.alerts if a.kind in TAKE_OUTS)),
        "fence_breaches": sum(v.fence_breached for v in sim.vehicles),
        "hung": any(e.startswith("bench:") for e in record.events),
        "events": record.events,
        "alerts": [
            str(a)
            for a in record.alerts
            if a.kind in ("hole_open", "spare_sent", "spare_joined", "stream_stalled", *TAKE_OUTS)
        ],
    }


def _triggers(record, sim, sim_t0: float) -> dict[int, list[tuple[str, float]]]:
    """Each drone's take-out layers by the show time each first acted on it, earliest first; PX4's
    own fence from the simulator (``sim_t0``: the show's start on the simulator's clock)."""
    first: dict[int, dict[str, float]] = {}
    for a in record.alerts:
        if a.kind in TAKE_OUTS and a.sysid is not None and a.t_s is not None:
            first.setdefault(a.sysid, {}).setdefault(a.kind, a.t_s)
    for v in sim.vehicles:
        if v.fence_breached_at_s is not None:
            first.setdefault(v.sysid, {})["px4_fence"] = v.fence_breached_at_s - sim_t0
    return {s: sorted(k.items(), key=lambda kv: kv[1]) for s, k in first.items()}


def _aborted_at(events: list[str]) -> float:
    """Show time the show left its plan for a way down to the ground (inf if it never did)."""
    times = [float(e.split()[0][2:]) for e in events if "abort: way down" in e and e.startswith("t=")]
    return min(times, default=float("inf"))


def _in_order(triggers: list[tuple[str, float]]) -> bool:
    """The geofence layers that acted did so in GEOFENCE_LAYERS' order, none skipped."""
    seen = [k for k, _ in triggers if k in GEOFENCE_LAYERS]
    return seen == list(GEOFENCE_LAYERS[: len(seen)])


def _for_time(refusal: str) -> bool:
    return "that the limits allow" in refusal or "no time for a way in" in refusal


def _grown(formation, count: int, grow: float):
    """``formation`` with ``count`` drones, its size grown by ``grow`` (an area for the count)."""
    placement = formation.placement
    if placement.size_m is not None:
        placement = replace(placement, size_m=placement.size_m * grow)
    return replace(formation, count=count, placement=placement)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--show", default="numbers", help="a show in configs/shows (default numbers)")
    ap.add_argument("--spares", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--share", type=float, default=0.05, help="share of the show's drones that fail (at least one)")
    ap.add_argument("--workers", type=int, help="GCS worker processes (default: the fleet in this process)")
    ap.add_argument("--aloft", action="store_true", help="spares wait aloft at the staging layer (--spares-aloft)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--drones", type=int, help="fly the show with this many drones (default: its own)")
    ap.add_argument("--hold-s", type=float, help="hold every formation this long (default: the show's own holds)")
    args = ap.parse_args()
    spec = load_spec(ROOT / "configs" / "shows" / f"{args.show}.toml")
    if args.drones:  # a formation of the fleet's count, as most are, takes the new count, and room for it
        own, grow = spec.fleet.drones, float(np.sqrt(args.drones / spec.fleet.drones))
        steps = tuple(
            replace(step, formation=_grown(step.formation, args.drones, grow)) if step.formation.count == own else step
            for step in spec.steps
        )
        spec = replace(spec, fleet=replace(spec.fleet, drones=args.drones), steps=steps)
    if args.hold_s is not None:
        spec = replace(spec, steps=tuple(replace(step, hold_s=args.hold_s) for step in spec.steps))
    show = plan_show(spec)
    runs = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        started = time.perf_counter()
        runs.append(campaign(show, args.spares, seed, args.share, args.workers, args.aloft))
        r = runs[-1]
        print(
            f"seed {seed}: flown in {time.perf_counter() - started:.0f} s: {r['holes']} holes, {r['refilled']} refilled "
            f"({r['too_late']} open too late), "
            f"join {r['join_s']}, min {r['min_airborne_m']} m, lost {r['drones_lost']}, hung {r['hung']}",
            file=sys.stderr,
            flush=True,
        )
    if args.json:
        print(json.dumps(runs, indent=2))
        return
    where = f", {args.workers} GCS workers" if args.workers else ""
    aloft = " waiting aloft" if args.aloft else " on the ground"
    held = f", formations held {args.hold_s:g} s" if args.hold_s is not None else ""
    print(f"{show.name}: {show.drones} drones + {args.spares} spares{aloft}, {args.seeds} seeds{where}{held}")
    print(
        "seed  faults                         holes refilled  join median/max s  min air m  lost  p99 ms  abort"
        "  PX4 fence  take-outs by layer"
    )
    for r in runs:
        faults = ", ".join(f"{f['kind']}:{f['drone']}@{f['t_s']:g}" for f in r["faults"])
        j = r["join_s"]
        join = f"{j['median']:.1f}/{j['max']:.1f}" if j["median"] is not None else "-"
        print(
            f"{r['seed']:>4}  {faults:<30} {r['holes']:>5} {r['refilled']:>8}  {join:>17}  {r['min_airborne_m']:>9.2f}"
            f"  {len(r['drones_lost']):>4}  {r['setpoint_p99_ms']:>6}  {'yes' if r['aborted'] else 'no':>5}"
            f"  {r['fence_breaches']:>9}  {', '.join(f'{k} {n}' for k, n in sorted(r['layers'].items()))}"
        )
        for line in r["alerts"]:
            print(f"      {line}")
    holes, filled, late, end = (sum(r[k] for r in runs) for k in ("holes", "refilled", "too_late", "at_the_end"))
    print(
        f"holes {holes}: {filled} refilled, {late} open too late, {end} opened as the formations or the show ended, "
        f"{holes - filled - late - end} other open"
    )
    for line in _layer_summary(runs):
        print(line)


def _layer_summary(runs: list[dict]) -> list[str]:
    """Per fault kind, the layer that acted first and how soon; then what the layers got wrong."""
    first: dict[str, dict[str, list[float]]] = {}
    for r in runs:
        for f in r["faults"]:
            layer, after = f["triggers"][0] if f["triggers"] else ("none", float("nan"))
            first.setdefault(f["kind"], {}).setdefault(layer, []).append(after)
    lines = ["first layer to act, per fault: count, seconds after the fault (median/max)"]
    for kind, layers in sorted(first.items()):
        cells = (
            f"{layer} {len(t)}" + (f" ({np.median(t):.1f}/{max(t):.1f} s)" if np.isfinite(t).all() else "")
            for layer, t in sorted(layers.items())
        )
        lines.append(f"  {kind:<8} " + ", ".join(cells))
    wrong = {
        "geofence layers out of order (bubble, predictive, PX4's fence)": "out_of_order",
        "faults no layer caught": "undetected",
        "drones taken out without a fault": "taken_out_unfailed",
    }
    return lines + [f"{what}: {sum(len(r[key]) for r in runs)}" for what, key in wrong.items()]


if __name__ == "__main__":
    main()
