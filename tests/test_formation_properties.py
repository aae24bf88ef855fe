"""Property tests: any text at any size either fits exactly or says what would fit, and that advice works."""

from __future__ import annotations

import re
import string

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from planner.errors import InputError
from planner.formation import FormationSpec, build_domain, make_formation
from planner.placement import Placement

VISIBLE = string.ascii_letters + string.digits + "!?&#%+=@"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    text=st.text(alphabet=VISIBLE, min_size=1, max_size=5),
    count=st.integers(min_value=2, max_value=60),
    size_m=st.floats(min_value=3.0, max_value=120.0),
    seed=st.integers(min_value=0, max_value=2**16),
)
def test_text_formation_fits_or_gives_working_advice(text, count, size_m, seed):
    spec = FormationSpec("text", text, count=count, seed=seed, placement=Placement(size_m=size_m))
    try:
        f = make_formation(spec)
    except InputError as exc:
        message = str(exc)
        assert "\n" not in message
        grow = re.search(r"size_m = ([0-9.]+)", message)
        assert grow, message
        spec = FormationSpec("text", text, count=count, seed=seed, placement=Placement(size_m=float(grow.group(1))))
        f = make_formation(spec)  # the advice must be right
    assert len(f) == count
    d, _ = cKDTree(f.points_m).query(f.points_m, k=2)
    assert d[:, 1].min() >= spec.min_spacing_m
    domain = build_domain(spec)
    uv = f.placement.fit(*domain.bounds()).inverse(f.points_m)
    assert domain.contains(uv).all()
    assert np.ptp(f.points_m, axis=0).max() <= spec.placement.size_m + 1e-6
