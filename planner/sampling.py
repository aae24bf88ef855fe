"""Blue-noise selection of exactly M points from dense candidates on a domain.

Every source (glyphs, shapes, pictures, curves, meshes) only has to produce dense, uniformly
distributed candidates lying on its domain. Selection is greedy farthest-point sampling (each new
point is the candidate farthest from those chosen, so the chosen set's minimum spacing is known
exactly), followed by farthest-point optimisation restricted to the candidates, which evens out the
spacing without ever lowering its minimum, while keeping every point on the domain.
"""

from __future__ import annotations

import numpy as np

from planner import neighbours

#: Candidates drawn per selected point; more gives slightly better spacing, slower.
CANDIDATES_PER_POINT = 16
SPREAD_ITERATIONS = 8


def min_spacing(points: np.ndarray) -> float:
    """Smallest distance between two distinct rows of ``points`` (inf for fewer than two)."""
    if len(points) < 2:
        return float("inf")
    dist, _ = neighbours.tree(points).query(points, k=2)
    return float(dist[:, 1].min())


def farthest_point_order(
    candidates: np.ndarray, count: int, start: int, stop_below: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Indices of ``count`` candidates chosen greedily farthest-first from ``start``.

    Returns ``(indices, gaps)`` where ``gaps[k]`` is the distance from the k-th chosen point to the
    ones chosen before it (``gaps[0]`` is inf). Gaps never increase, so the first k points have a
    minimum spacing of exactly ``gaps[k-1]``. With ``stop_below``, the order ends before the first
    point that would come closer than that to the ones chosen.
    """
    n = len(candidates)
    count = min(count, n)
    cols = [np.ascontiguousarray(candidates[:, j]) for j in range(candidates.shape[1])]
    nearest_sq = np.full(n, np.inf)
    scratch = np.empty(n)
    sq = np.empty(n)
    indices = np.empty(count, dtype=np.intp)
    gaps = np.empty(count)
    gaps[0] = np.inf
    i = start
    for k in range(count):
        indices[k] = i
        if k:
            gaps[k] = np.sqrt(nearest_sq[i])
        np.subtract(cols[0], cols[0][i], out=scratch)
        np.multiply(scratch, scratch, out=sq)
        for c in cols[1:]:
            np.subtract(c, c[i], out=scratch)
            scratch *= scratch
            sq += scratch
        np.minimum(nearest_sq, sq, out=nearest_sq)
        i = int(np.argmax(nearest_sq))
        if nearest_sq[i] < stop_below * stop_below:
            return indices[: k + 1], gaps[: k + 1]
    return indices, gaps


def _nearest_neighbour(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dist, idx = neighbours.tree(points).query(points, k=2)
    return dist[:, 1], idx[:, 1]


def spread_on_candidates(candidates: np.ndarray, chosen: np.ndarray, iterations: int = SPREAD_ITERATIONS) -> np.ndarray:
    """Farthest-point optimisation restricted to the candidates, all points at once.

    Each point moves to the candidate of its own Voronoi cell that is farthest from every other
    point. Moves that would bring any point below the current minimum spacing are undone, so the
    minimum spacing never decreases while the typical spacing evens out.
    """
    current = chosen.copy()
    nn, _ = _nearest_neighbour(candidates[current])
    for _ in range(iterations):
        dist, owner = neighbours.tree(candidates[current], len(candidates)).query(candidates, k=2)
        own, clearance = owner[:, 0], dist[:, 1]
        order = np.lexsort((-clearance, own))
        best = order[np.r_[True, own[order][1:] != own[order][:-1]]]
        who = own[best]
        gain = clearance[best] > nn[who] * (1 + 1e-9)
        if not gain.any():
            break
        proposal = current.copy()
        proposal[who[gain]] = best[gain]
        floor = nn.min()
        for _ in range(50):
            nn_new, neighbour = _nearest_neighbour(candidates[proposal])
            bad = nn_new < floor * (1 - 1e-12)
            if not bad.any():
                break
            moved = proposal != current
            undo = bad & moved
            undo[neighbour[bad]] |= moved[neighbour[bad]]
            proposal[undo] = current[undo]
        current = proposal
        nn, _ = _nearest_neighbour(candidates[current])
    return current


def capacity_bound(candidates: np.ndarray, spacing: float) -> int:
    """At most this many candidates can be ``spacing`` apart: one per occupied grid cell whose
    diagonal is shorter than the spacing (cheap, so impossible counts are refused at once)."""
    cell = spacing / np.sqrt(candidates.shape[1]) * (1 - 1e-9)
    return len(np.unique(np.floor(candidates / cell).astype(np.int64), axis=0))


def select_blue_noise(candidates: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of exactly ``count`` evenly spread candidates (fewer only if there are fewer)."""
    if count <= 0:
        return np.empty(0, dtype=np.intp)
    start = int(rng.integers(len(candidates)))
    chosen, _ = farthest_point_order(candidates, count, start)
    if len(chosen) < 3:
        return chosen
    return spread_on_candidates(candidates, chosen)


def select_at_spacing(candidates: np.ndarray, spacing: float, limit: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of as many candidates as fit with every pair at least ``spacing`` apart (≤ limit)."""
    start = int(rng.integers(len(candidates)))
    chosen, gaps = farthest_point_order(candidates, limit, start, stop_below=spacing)
    fitting = int(np.searchsorted(-gaps, -spacing, side="right"))
    chosen = chosen[:fitting]
    if len(chosen) < 3:
        return chosen
    return spread_on_candidates(candidates, chosen)
