"""The separation certificate: the minimum distance between every pair of drones over a whole
show, in continuous time, not at samples.

For a synchronised straight-line stage the relative position of drones i and j is
``(a_i - a_j) + s (d_i - d_j)``, affine in the shared progress s, so its closest approach over an
interval of s is a closed form. Pairs are culled per slice of s with a KD-tree on the slice's
sub-segment midpoints, padded by the sub-segments' half-lengths, so no pair that can come within
the radius is missed and far pairs are never examined (no N^2 work per instant).

Per-drone polynomials (shows made elsewhere) get a rigorous lower bound instead: see
``poly_closest``.

Downwash: with ``downwash_ratio`` k > 1 the keep-out volume is an ellipsoid k times taller than
wide; distances are measured after dividing vertical offsets by k.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner import neighbours
from planner.kernels import Kernels
from planner.kinematics import poly_maxima
from planner.trajectory import HoldStage, LineStage, PolyStage, RigidStage, Trajectory

VIOLATION_DTYPE = np.dtype(
    [("i", np.int64), ("j", np.int64), ("distance_m", float), ("time_s", float), ("stage", np.int64)]
)


@dataclass(frozen=True)
class SeparationReport:
    threshold_m: float
    min_distance_m: float
    pair: tuple[int, int]
    time_s: float
    violations: np.ndarray  # VIOLATION_DTYPE, one row per pair and stage, closest first
    downwash_ratio: float = 1.0
    pairs_checked: int = 0

    @property
    def ok(self) -> bool:
        return len(self.violations) == 0


def _metric(points: np.ndarray, ratio: float) -> np.ndarray:
    return points if ratio == 1.0 else points * np.array([1.0, 1.0, 1.0 / ratio])


#: Up to this many drones a stage's pairs are all checked in closed form (cheaper than culling:
#: about 8 ns a pair here, against KD-tree slices that grow with the path lengths).
ALL_PAIRS_UP_TO = 3000
#: Longest sub-segment per slice, in culling radii (fewer slices against more pairs per slice).
SUBSEGMENT = 2.0


def _closest_on_interval(start, delta, i, j, s_lo, s_hi):
    """Exact closest approach of pairs (i, j) for progress s in [s_lo, s_hi]: (distance, s)."""
    dist = np.empty(len(i))
    when = np.empty(len(i))
    for k in range(len(i)):
        a, b = i[k], j[k]
        da0, da1, da2 = start[a, 0] - start[b, 0], start[a, 1] - start[b, 1], start[a, 2] - start[b, 2]
        dd0, dd1, dd2 = delta[a, 0] - delta[b, 0], delta[a, 1] - delta[b, 1], delta[a, 2] - delta[b, 2]
        dd = dd0 * dd0 + dd1 * dd1 + dd2 * dd2
        s = s_lo if dd == 0.0 else -(da0 * dd0 + da1 * dd1 + da2 * dd2) / dd
        s = min(max(s, s_lo), s_hi)
        e0, e1, e2 = da0 + s * dd0, da1 + s * dd1, da2 + s * dd2
        dist[k] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        when[k] = s
    return dist, when


def _closest_to(a, x, y, z, u, v, w, dist2, when):
    """Squared closest approach over s in [0, 1] of drone a to every later drone (SIMD loop)."""
    for b in range(a + 1, len(x)):
        da0, da1, da2 = x[a] - x[b], y[a] - y[b], z[a] - z[b]
        dd0, dd1, dd2 = u[a] - u[b], v[a] - v[b], w[a] - w[b]
        dd = dd0 * dd0 + dd1 * dd1 + dd2 * dd2 + 1e-300
        dot = da0 * dd0 + da1 * dd1 + da2 * dd2
        s = min(max(-dot / dd, 0.0), 1.0)
        dist2[b] = da0 * da0 + da1 * da1 + da2 * da2 + s * (2.0 * dot + s * dd)
        when[b] = s


def _all_pairs_closest(start, delta, radius):
    """Every pair closer than ``radius`` at its closest approach, and the closest pair of all."""
    n = len(start)
    x, y, z = start[:, 0].copy(), start[:, 1].copy(), start[:, 2].copy()
    u, v, w = delta[:, 0].copy(), delta[:, 1].copy(), delta[:, 2].copy()
    dist2, when = np.empty(n), np.empty(n)
    out_i = [np.int64(0) for _ in range(0)]
    out_j = [np.int64(0) for _ in range(0)]
    out_d = [0.0 for _ in range(0)]
    out_s = [0.0 for _ in range(0)]
    best, best_i, best_j, best_s = np.inf, -1, -1, 0.0
    r2 = radius * radius
    for a in range(n):
        _closest_to(a, x, y, z, u, v, w, dist2, when)
        for b in range(a + 1, n):
            e = dist2[b]
            if e < r2:
                out_i.append(a)
                out_j.append(b)
                out_d.append(np.sqrt(max(e, 0.0)))
                out_s.append(when[b])
            if e < best:
                best, best_i, best_j, best_s = e, a, b, when[b]
    if best_i >= 0 and best >= r2:
        out_i.append(best_i)
        out_j.append(best_j)
        out_d.append(np.sqrt(max(best, 0.0)))
        out_s.append(best_s)
    return (
        np.array(out_i, np.int64),
        np.array(out_j, np.int64),
        np.array(out_d, np.float64),
        np.array(out_s, np.float64),
    )


KERNELS = Kernels(globals(), _closest_on_interval={}, _closest_to={"fastmath": True}, _all_pairs_closest={})


def line_closest(
    start: np.ndarray, delta: np.ndarray, radius: float, stop_below: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Every pair that comes within ``radius`` during s in [0, 1]: (i, j, distance, s), each pair's
    closest approach once (up to ALL_PAIRS_UP_TO drones, the closest pair too even if farther).
    Also returns how many pair-slices were examined. With ``stop_below``,
    the search ends at the first slice with a pair closer than that (slices from s = 1 down:
    drones crowd near the formation they arrive in)."""
    n = len(start)
    if n <= ALL_PAIRS_UP_TO:
        KERNELS.for_work(n * (n - 1) / 2)
        i, j, d, s = _all_pairs_closest(np.ascontiguousarray(start, float), np.ascontiguousarray(delta, float), radius)
        return i, j, d, s, n * (n - 1) // 2
    lengths = np.linalg.norm(delta, axis=1)
    # Sub-segments at most SUBSEGMENT x radius long: the KD-tree query radius grows by as much.
    slices = max(1, int(np.ceil(lengths.max(initial=0.0) / (SUBSEGMENT * radius))))
    edges = np.linspace(0.0, 1.0, slices + 1)
    half = lengths.max(initial=0.0) / (2 * slices)
    found_i, found_j, found_d, found_s = [], [], [], []
    examined = 0
    for s_lo, s_hi in zip(edges[-2::-1], edges[:0:-1]):
        mid = start + 0.5 * (s_lo + s_hi) * delta
        # Unbalanced, uncompacted trees build faster; each is queried once.
        pairs = neighbours.tree(mid, balanced_tree=False, compact_nodes=False).query_pairs(
            radius + 2 * half, output_type="ndarray"
        )
        if len(pairs) == 0:
            continue
        examined += len(pairs)
        i, j = pairs[:, 0], pairs[:, 1]
        KERNELS.for_work(len(i))
        dist, s = _closest_on_interval(start, delta, i, j, s_lo, s_hi)
        near = dist < radius
        found_i.append(i[near]), found_j.append(j[near]), found_d.append(dist[near]), found_s.append(s[near])
        if (dist < stop_below).any():
            break
    i, j, d, s = (np.concatenate(x) if x else np.empty(0) for x in (found_i, found_j, found_d, found_s))
    i, j = i.astype(np.int64), j.astype(np.int64)
    if len(i) == 0:
        return i, j, d, s, examined
    order = np.lexsort((d, j, i))
    i, j, d, s = i[order], j[order], d[order], s[order]
    first = np.r_[True, (i[1:] != i[:-1]) | (j[1:] != j[:-1])]
    return i[first], j[first], d[first], s[first], examined


def _hold_closest(pos: np.ndarray, radius: float):
    if len(pos) <= ALL_PAIRS_UP_TO:
        KERNELS.for_work(len(pos) * (len(pos) - 1) / 2)
        i, j, d, _ = _all_pairs_closest(np.ascontiguousarray(pos, float), np.zeros((len(pos), 3)), radius)
        return i, j, d
    pairs = neighbours.tree(pos).query_pairs(radius, output_type="ndarray")
    if len(pairs) == 0:
        empty = np.empty(0)
        return empty.astype(np.int64), empty.astype(np.int64), empty
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    return pairs[:, 0], pairs[:, 1], d


#: Sub-samples per coarse interval when bounding a pair on per-drone polynomials, first for all
#: candidate pairs, then again for those that come near the radius (a tighter bound).
POLY_SUBSAMPLES = 32
POLY_REFINE = 1024


def _pair_lower_bound(stage: PolyStage, i, j, t_mid, dt, m: int, ratio: float, speeds: np.ndarray):
    """Lower bound of each pair's distance over [t_mid - dt/2, t_mid + dt/2], and the time of it."""
    sub = ((np.arange(m) + 0.5) / m - 0.5) * dt  # offsets
    tt = (t_mid[:, None] + sub[None, :]).ravel()
    ii, jj = np.repeat(i, m), np.repeat(j, m)
    d = np.linalg.norm(_metric(stage.at(ii, tt), ratio) - _metric(stage.at(jj, tt), ratio), axis=1).reshape(len(i), m)
    lower = d - (speeds[i] + speeds[j])[:, None] * (dt / m) / 2
    best = np.argmin(lower, axis=1)
    return np.maximum(lower[np.arange(len(i)), best], 0.0), tt.reshape(len(i), m)[np.arange(len(i)), best]


def poly_closest(stage: PolyStage, radius: float, ratio: float, speeds: np.ndarray):
    """Pairs of a PolyStage that may come within ``radius``, with a rigorous lower bound on their
    distance and the time of the closest sample.

    The distance between drones i and j changes no faster than v_i + v_j (their maximum speeds,
    exact from the polynomials). Coarse samples every dt with v_max dt = radius find, with a
    KD-tree, every pair that could be within ``radius`` in the surrounding interval; those pairs
    are then sampled finely and each sample's distance is lowered by what the pair could close
    in half a fine step. The result is never above the true minimum.
    """
    duration = stage.duration_s
    vmax = float(speeds.max(initial=0.0))
    dt = duration if vmax == 0 else max(radius / vmax, 1e-3)
    steps = max(1, int(np.ceil(duration / dt)))
    dt = duration / steps if duration > 0 else 0.0
    out_i, out_j, out_d, out_t = [], [], [], []
    examined = 0
    for k in range(steps):
        t_mid = (k + 0.5) * dt
        pos = _metric(stage.evaluate(t_mid), ratio)
        pairs = neighbours.tree(pos).query_pairs(radius + vmax * dt, output_type="ndarray")
        if len(pairs) == 0:
            continue
        i, j = pairs[:, 0], pairs[:, 1]
        reach = (speeds[i] + speeds[j]) * dt / 2
        keep = np.linalg.norm(pos[i] - pos[j], axis=1) <= radius + reach
        i, j = i[keep], j[keep]
        if len(i) == 0:
            continue
        examined += len(i)
        mids = np.full(len(i), t_mid)
        low, when = _pair_lower_bound(stage, i, j, mids, dt, POLY_SUBSAMPLES, ratio, speeds)
        near = low < radius
        i, j, low, when, mids = i[near], j[near], low[near], when[near], mids[near]
        # Close to the radius: bound again on a much finer grid, which tightens the bound.
        again = low < radius
        if again.any():
            low[again], when[again] = _pair_lower_bound(
                stage, i[again], j[again], mids[again], dt, POLY_REFINE, ratio, speeds
            )
        out_i.append(i), out_j.append(j), out_d.append(low), out_t.append(when)
    i, j, d, t = (np.concatenate(x) if x else np.empty(0) for x in (out_i, out_j, out_d, out_t))
    i, j = i.astype(np.int64), j.astype(np.int64)
    if len(i) == 0:
        return i, j, d, t, examined
    order = np.lexsort((d, j, i))  # each pair once, at its closest
    i, j, d, t = i[order], j[order], d[order], t[order]
    first = np.r_[True, (i[1:] != i[:-1]) | (j[1:] != j[:-1])]
    return i[first], j[first], d[first], t[first], examined


def certify_stage(
    stage, threshold_m: float, downwash_ratio: float = 1.0, first_violation: bool = False
) -> SeparationReport:
    """The exact minimum over one stage (times relative to the stage's start).

    ``first_violation``: a straight-line stage may stop at the first pair found too close (the
    report then holds some violations, not all, and its minimum is only an upper bound)."""
    if not threshold_m > 0:
        raise ValueError(f"separation threshold must be positive, got {threshold_m}")
    radius = 1.5 * threshold_m
    while True:
        turn = isinstance(stage, RigidStage) and (stage.keeps_vertical or downwash_ratio == 1.0)
        if isinstance(stage, PolyStage) and not turn:
            vxy, vz, _, _ = poly_maxima(stage)
            speeds = np.hypot(vxy, vz)  # an upper bound of each drone's speed
            i, j, d, t, examined = poly_closest(stage, radius, downwash_ratio, speeds)
        elif (
            turn or isinstance(stage, HoldStage) or stage.duration_s == 0 or (stage.delta_m == stage.delta_m[:1]).all()
        ):
            # Held, or moved as one rigid body (takeoff, landing, a turning formation): every
            # distance stays what it was at the start (a turn's cubics less their deviation).
            i, j, d = _hold_closest(_metric(stage.start_m, downwash_ratio), radius)
            if turn:
                d = d - 2 * stage.deviation_m * downwash_ratio
            t, examined = np.zeros(len(i)), len(i)
        else:
            i, j, d, s, examined = line_closest(
                _metric(stage.start_m, downwash_ratio),
                _metric(stage.delta_m, downwash_ratio),
                radius,
                threshold_m - 1e-9 if first_violation else 0.0,
            )
            t = s  # progress for now; only the reported rows are turned into times below
        if len(i) or radius > 1e6 or len(stage.start_m) < 2:
            break
        radius *= 4  # nobody within the radius: widen it to find the true minimum
    rows = np.empty(len(i), VIOLATION_DTYPE)
    rows["i"], rows["j"], rows["distance_m"], rows["time_s"], rows["stage"] = i, j, d, t, 0
    if len(rows) == 0:
        return SeparationReport(threshold_m, float("inf"), (-1, -1), 0.0, rows, downwash_ratio, examined)
    keep = rows["distance_m"] < threshold_m - 1e-9
    keep[np.argmin(rows["distance_m"])] = True
    rows = rows[keep]
    if isinstance(stage, LineStage) and stage.duration_s > 0:
        rows["time_s"] = stage.profile.times_at(rows["time_s"])
    best = rows[np.argmin(rows["distance_m"])]
    bad = rows[rows["distance_m"] < threshold_m - 1e-9]
    return SeparationReport(
        threshold_m,
        float(best["distance_m"]),
        (int(best["i"]), int(best["j"])),
        float(best["time_s"]),
        bad[np.argsort(bad["distance_m"], kind="stable")],
        downwash_ratio,
        examined,
    )


def merge(reports, time_offsets_s, stage_offsets) -> SeparationReport:
    """One report for consecutive parts of a show, each already certified on its own."""
    reports = list(reports)
    shifted = []
    for r, t0, k0 in zip(reports, time_offsets_s, stage_offsets):
        v = r.violations.copy()
        v["time_s"] += t0
        v["stage"] += k0
        shifted.append(v)
    violations = np.concatenate(shifted) if shifted else np.empty(0, VIOLATION_DTYPE)
    violations = violations[np.argsort(violations["distance_m"], kind="stable")]
    k = int(np.argmin([r.min_distance_m for r in reports]))
    best = reports[k]
    return SeparationReport(
        best.threshold_m,
        best.min_distance_m,
        best.pair,
        best.time_s + list(time_offsets_s)[k],
        violations,
        best.downwash_ratio,
        sum(r.pairs_checked for r in reports),
    )


def certify_stages(
    stages, threshold_m: float, downwash_ratio: float = 1.0, first_violation: bool = False
) -> SeparationReport:
    """Minimum pairwise distance over consecutive stages, and every pair closer than the threshold
    (or, with ``first_violation``, enough to know that there is one)."""
    stages = list(stages)
    starts = np.concatenate([[0.0], np.cumsum([s.duration_s for s in stages])])[:-1]
    return merge(
        (certify_stage(s, threshold_m, downwash_ratio, first_violation) for s in stages), starts, range(len(stages))
    )


def certify(trajectory: Trajectory, threshold_m: float, downwash_ratio: float = 1.0) -> SeparationReport:
    return certify_stages(trajectory.stages, threshold_m, downwash_ratio)
