"""Planning during a flight, in a process of its own.

A way down, a spare's way in or a held drone's descent is CPU-bound Python. In a thread of the
process that streams the setpoints it takes the interpreter's lock from the stream: every MAVSDK
call the stream makes gives the lock up and waits up to the switch interval (5 ms) to get it back.
Measured with the 40-drone wheel on `dls fly --sim`: a busy thread stretched the 50 ms ticks to
246 ms at the 99th percentile and 416 ms at worst, and the drones, left on stale setpoints, all
left their bubbles together. A process of its own shares no lock with the stream; its inputs and
answers (a show's trajectories, a few hundred kB) cross in about a millisecond.
"""

from __future__ import annotations

import asyncio
import importlib
import multiprocessing
import os
import signal
from concurrent.futures import BrokenExecutor, ProcessPoolExecutor
from functools import partial

#: What the planning process loads before its first call.
MODULES = ("planner.descent", "planner.insertion", "planner.leaving", "fleet.ways_out")
#: Its CPU priority below the stream's: it takes what the stream leaves (about a quarter of a
#: core against a busy one, all of an idle one).
NICE = 5


def _prepare() -> None:
    # Ctrl-C in `dls fly` reaches the whole process group and means "abort to the ground": the
    # process that must plan that way down cannot be the one it kills.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.nice(NICE)


def _load() -> None:
    for name in MODULES:
        importlib.import_module(name)


class PlanningProcess:
    """Runs planner functions in a worker process, so that the stream never waits for them.
    ``start`` it early (the worker comes up while the drones connect); if the worker is gone,
    the call runs in a thread of this process instead (slower to the stream, never refused),
    and a new worker is started for the next. As with any multiprocessing, a script flying a
    fleet runs its main code under ``if __name__ == "__main__":`` (the worker imports the script)."""

    def __init__(self) -> None:
        self._pool: ProcessPoolExecutor | None = None

    def start(self) -> None:
        if self._pool is not None:
            return
        context = multiprocessing.get_context("forkserver")  # (MAVSDK runs threads here: never fork it)
        self._pool = ProcessPoolExecutor(1, mp_context=context, initializer=_prepare)
        self._pool.submit(_load)  # the worker up and its modules loaded now, not at the first emergency

    async def run(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` in the worker; its exceptions are raised here."""
        self.start()
        call = partial(fn, *args, **kwargs)
        loop = asyncio.get_running_loop()
        try:
            return await loop.run_in_executor(self._pool, call)
        except BrokenExecutor:
            self.close()
            return await loop.run_in_executor(None, call)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
