"""The planner's numba kernels: compiled only where they pay, and the same answers either way.

Each check runs in a fresh interpreter, since compiling rebinds the kernels for the whole process.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

from conftest import ROOT, SHOWS


def _python(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_compiled_kernels_answer_as_the_interpreted_ones():
    out = _python(
        """
        import numpy as np
        from planner import lap, separation, timing
        from planner.limits import Limits

        rng = np.random.default_rng(7)
        start, delta = rng.uniform(0, 20, (60, 3)), rng.uniform(-15, 15, (60, 3))
        cost = rng.uniform(0, 100, (40, 55))
        cost[3, :50] = np.inf
        profile = timing.line_profile(delta, Limits())
        s = rng.uniform(0, 1, 200)

        def run():
            col, u, v, _ = lap.solve_dense(cost)
            return [
                *separation._all_pairs_closest(start, delta, 4.0),
                col, u, v, np.array([lap.worst_reduced_cost(cost, u, v)]),
                profile.times_at(s),
            ]

        plain = run()
        assert not any(k.compiled for k in (lap.KERNELS, separation.KERNELS, timing.KERNELS))
        for k in (lap.KERNELS, separation.KERNELS, timing.KERNELS):
            k.compile()
        compiled = run()
        for a, b in zip(plain, compiled):
            assert a.shape == b.shape and np.allclose(a, b, rtol=1e-12, atol=1e-12), (a, b)
        print("same", len(plain))
        """
    )
    assert out.split() == ["same", "9"]


def test_a_small_show_plans_without_loading_numba_trimesh_scipy_spatial_toppra_or_matplotlib():
    """numba costs ~0.7 s per process before it runs anything, scipy.spatial ~0.5 s, toppra (with
    the matplotlib and scipy.interpolate it loads) about a second; a 16-drone still show needs none."""
    out = _python(
        f"""
        import sys
        from planner.show import plan_show
        from planner.spec import load_spec

        show = plan_show(load_spec({str(SHOWS / "letters.toml")!r}))
        assert show.separation.min_distance_m >= 1.5
        print(*(name in sys.modules for name in ("numba", "trimesh", "scipy.spatial", "toppra", "matplotlib")))
        """
    )
    assert out.split() == ["False"] * 5


def test_dls_fly_loads_matplotlib_only_to_draw_its_report():
    """matplotlib takes half a second to load: a refused `dls fly` would wait for it, and a flight
    would start connecting that much later."""
    out = _python(
        """
        import sys
        import gcs.fly
        print("matplotlib" in sys.modules)
        """
    )
    assert out.split() == ["False"]
