"""Numba kernels compiled only for problems big enough to pay for it.

Importing numba and loading even its cached machine code costs about 0.7 s in every new process:
more than planning and certifying a show of a few dozen drones takes in plain Python. So the
planner's kernels are plain Python functions (within numba's subset), and each module registers
them in a ``Kernels`` group. Before calling one, a caller says how much work the call is; above
``COMPILE_ABOVE`` the group is compiled (once per process, from numba's on-disk cache after the
first run) and its names in the module are rebound to the compiled functions, so kernels calling
each other call compiled code too. Below it the same code runs interpreted.
"""

from __future__ import annotations

#: Inner-loop iterations (pairs, matrix cells, bisection steps) above which compiling pays:
#: interpreted, about 0.5-1 us each, so 20,000 is 10-20 ms, against ~0.7 s to load numba.
COMPILE_ABOVE = 20_000


class Kernels:
    """The kernels of one module, by name, with their numba options (e.g. ``fastmath``)."""

    def __init__(self, namespace: dict, **options: dict) -> None:
        self._namespace, self._options = namespace, options
        self.compiled = False

    def for_work(self, work: float) -> None:
        """Make sure a call of about ``work`` inner iterations runs at the speed it needs."""
        if not self.compiled and work > COMPILE_ABOVE:
            self.compile()

    def compile(self) -> None:
        """Rebind every kernel of the group to its compiled version (cached on disk by numba)."""
        if self.compiled:
            return
        from numba import njit

        for name, options in self._options.items():
            self._namespace[name] = njit(cache=True, **options)(self._namespace[name])
        self.compiled = True
