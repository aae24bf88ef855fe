"""The dense neighbour search small shows use answers exactly as scipy's k-d tree does."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from planner import neighbours


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40), m=st.integers(1, 30), k=st.integers(1, 6), dims=st.integers(2, 4), seed=st.integers(0, 10_000)
)
def test_dense_query_matches_the_kd_tree(n, m, k, dims, seed):
    rng = np.random.default_rng(seed)
    points, queries = rng.normal(size=(n, dims)), rng.normal(size=(m, dims))
    dist, idx = neighbours.tree(points).query(queries, k)
    want_dist, want_idx = cKDTree(points).query(queries, k)
    np.testing.assert_allclose(dist, want_dist)
    finite = np.isfinite(want_dist)
    np.testing.assert_array_equal(np.where(finite, idx, -1), np.where(finite, want_idx, -1))
    assert (idx[~finite] == n).all()  # missing neighbours as cKDTree gives them


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 60), r=st.floats(0.0, 3.0), seed=st.integers(0, 10_000))
def test_dense_pairs_match_the_kd_tree(n, r, seed):
    points = np.random.default_rng(seed).uniform(0, 5, size=(n, 3))
    pairs = neighbours.tree(points).query_pairs(r, output_type="ndarray")
    want = cKDTree(points).query_pairs(r, output_type="ndarray")
    assert {tuple(p) for p in pairs} == {tuple(p) for p in want.reshape(-1, 2)}
    assert (pairs[:, 0] < pairs[:, 1]).all()


def test_big_sets_use_the_kd_tree():
    assert isinstance(neighbours.tree(np.zeros((2000, 3))), cKDTree)
    assert isinstance(neighbours.tree(np.zeros((50, 3)), queries=30_000), cKDTree)
    assert not isinstance(neighbours.tree(np.zeros((500, 3))), cKDTree)
