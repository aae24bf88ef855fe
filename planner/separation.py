"""The separation certificate: the minimum distance between every pair of drones over a whole
show, in continuous time, not at samples.

For a synchronised straight-line stage the relative position of drones i and j is
``(a_i - a_j) + s (d_i - d_j)``, affine in the shared progress s, so its closest approach over an
interval of s is a closed form. Pairs are culled per slice of s with a KD-tree on the slice's
sub-segment midpoints, padded by the sub-segments' half-lengths, so no pair that can come within
the radius is missed and far pairs are never examined (no N^2 work per instant).

Downwash: with ``downwash_ratio`` k > 1 the keep-out volume is an ellipsoid k times taller than
wide; distances are measured after dividing vertical offsets by k.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planner.trajectory import HoldStage, LineStage, Trajectory

VIOLATION_DTYPE = np.dtype([("i", np.int64), ("j", np.int64), ("distance_m", float), ("time_s", float), ("stage", np.int64)])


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


def line_closest(start: np.ndarray, delta: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Every pair that comes within ``radius`` during s in [0, 1]: (i, j, distance, s), each pair's
    closest approach once. Also returns how many pair-slices were examined."""
    lengths = np.linalg.norm(delta, axis=1)
    slices = max(1, int(np.ceil(2.0 * lengths.max(initial=0.0) / radius)))
    edges = np.linspace(0.0, 1.0, slices + 1)
    half = lengths.max(initial=0.0) / (2 * slices)
    found_i, found_j, found_d, found_s = [], [], [], []
    examined = 0
    for s_lo, s_hi in zip(edges[:-1], edges[1:]):
        mid = start + 0.5 * (s_lo + s_hi) * delta
        pairs = cKDTree(mid).query_pairs(radius + 2 * half, output_type="ndarray")
        if len(pairs) == 0:
            continue
        examined += len(pairs)
        i, j = pairs[:, 0], pairs[:, 1]
        da, dd = start[i] - start[j], delta[i] - delta[j]
        dd2 = np.einsum("ij,ij->i", dd, dd)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(dd2 > 0, -np.einsum("ij,ij->i", da, dd) / dd2, s_lo)
        s = np.clip(s, s_lo, s_hi)
        dist = np.linalg.norm(da + s[:, None] * dd, axis=1)
        near = dist < radius
        found_i.append(i[near]), found_j.append(j[near]), found_d.append(dist[near]), found_s.append(s[near])
    i, j, d, s = (np.concatenate(x) if x else np.empty(0) for x in (found_i, found_j, found_d, found_s))
    i, j = i.astype(np.int64), j.astype(np.int64)
    if len(i) == 0:
        return i, j, d, s, examined
    order = np.lexsort((d, j, i))
    i, j, d, s = i[order], j[order], d[order], s[order]
    first = np.r_[True, (i[1:] != i[:-1]) | (j[1:] != j[:-1])]
    return i[first], j[first], d[first], s[first], examined


def _hold_closest(pos: np.ndarray, radius: float):
    pairs = cKDTree(pos).query_pairs(radius, output_type="ndarray")
    if len(pairs) == 0:
        empty = np.empty(0)
        return empty.astype(np.int64), empty.astype(np.int64), empty
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    return pairs[:, 0], pairs[:, 1], d


def certify(trajectory: Trajectory, threshold_m: float, downwash_ratio: float = 1.0) -> SeparationReport:
    """Minimum pairwise distance over the whole trajectory, and every pair closer than the threshold."""
    radius = 1.5 * threshold_m
    while True:
        rows, examined = [], 0
        for k, (stage, t0) in enumerate(zip(trajectory.stages, trajectory.starts_s)):
            if isinstance(stage, HoldStage) or stage.duration_s == 0:
                i, j, d = _hold_closest(_metric(stage.start_m, downwash_ratio), radius)
                t = np.full(len(i), t0)
                examined += len(i)
            else:
                i, j, d, s, n = line_closest(_metric(stage.start_m, downwash_ratio), _metric(stage.delta_m, downwash_ratio), radius)
                t = t0 + stage.profile.times_at(s)
                examined += n
            block = np.empty(len(i), VIOLATION_DTYPE)
            block["i"], block["j"], block["distance_m"], block["time_s"], block["stage"] = i, j, d, t, k
            rows.append(block)
        close = np.concatenate(rows) if rows else np.empty(0, VIOLATION_DTYPE)
        if len(close) or radius > 1e6:
            break
        radius *= 4  # nobody within the radius: widen it to find the true minimum
    if len(close) == 0:
        return SeparationReport(threshold_m, float("inf"), (-1, -1), 0.0, close, downwash_ratio, examined)
    close = close[np.argsort(close["distance_m"], kind="stable")]
    best = close[0]
    return SeparationReport(
        threshold_m=threshold_m,
        min_distance_m=float(best["distance_m"]),
        pair=(int(best["i"]), int(best["j"])),
        time_s=float(best["time_s"]),
        violations=close[close["distance_m"] < threshold_m - 1e-9],
        downwash_ratio=downwash_ratio,
        pairs_checked=examined,
    )


def certify_stages(stages, threshold_m: float, downwash_ratio: float = 1.0) -> SeparationReport:
    return certify(Trajectory(tuple(stages)), threshold_m, downwash_ratio)
