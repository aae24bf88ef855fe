"""Nearest neighbours and close pairs: brute force for small sets, scipy's k-d tree for big ones.

Importing ``scipy.spatial`` costs about half a second in every new process (it pulls in
``scipy.sparse`` and ``scipy.linalg``), more than planning a show of a few dozen drones takes. Up to
``BRUTE_PAIRS`` point pairs a dense numpy search answers the same questions in milliseconds, so a
small show never loads it. ``tree(points)`` returns an object with the two cKDTree methods the
planner uses, ``query`` and ``query_pairs``, with cKDTree's semantics.
"""

from __future__ import annotations

import numpy as np

#: Point pairs (points x queries) up to which a dense search is used: 10^6 pairs is ~20 ms.
BRUTE_PAIRS = 1_000_000


class _Dense:
    """cKDTree's ``query`` and ``query_pairs`` by a dense search, for small sets."""

    def __init__(self, points: np.ndarray) -> None:
        self.data = np.asarray(points, dtype=float)
        self.n = len(self.data)

    def _squared(self, queries: np.ndarray) -> np.ndarray:
        out = np.zeros((len(queries), self.n))
        for k in range(self.data.shape[1]):  # a coordinate at a time: no (m, n, dims) temporary
            diff = np.subtract.outer(queries[:, k], self.data[:, k])
            out += diff * diff
        return out

    def query(self, x: np.ndarray, k: int = 1):
        """Distances and indices of each query's ``k`` nearest points, nearest first."""
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        queries = np.atleast_2d(x)
        d2 = self._squared(queries)
        kk = min(k, self.n)
        idx = np.argpartition(d2, kk - 1, axis=1)[:, :kk] if kk < self.n else np.tile(np.arange(self.n), (len(d2), 1))
        near = np.take_along_axis(d2, idx, axis=1)
        order = np.argsort(near, axis=1, kind="stable")
        idx, dist = np.take_along_axis(idx, order, axis=1), np.sqrt(np.take_along_axis(near, order, axis=1))
        if kk < k:  # as cKDTree: missing neighbours are at infinity, index n
            dist = np.pad(dist, ((0, 0), (0, k - kk)), constant_values=np.inf)
            idx = np.pad(idx, ((0, 0), (0, k - kk)), constant_values=self.n)
        if k == 1:
            dist, idx = dist[:, 0], idx[:, 0]
        return (dist[0], idx[0]) if single else (dist, idx)

    def query_pairs(self, r: float, output_type: str = "ndarray", **_options) -> np.ndarray:
        """Every pair ``i < j`` at most ``r`` apart, as an (m, 2) array."""
        if output_type != "ndarray":
            raise ValueError("only output_type='ndarray' is supported")
        i, j = np.triu_indices(self.n, 1)
        diff = self.data[i] - self.data[j]
        close = np.einsum("ij,ij->i", diff, diff) <= r * r
        return np.column_stack([i[close], j[close]]).astype(np.intp)


def tree(points: np.ndarray, queries: int | None = None, **options):
    """A neighbour search over ``points`` for about ``queries`` queries (default: as many as points).

    ``options`` go to cKDTree when one is built.
    """
    n = len(points)
    if n * (n if queries is None else queries) <= BRUTE_PAIRS:
        return _Dense(points)
    from scipy.spatial import cKDTree

    return cKDTree(points, **options)
