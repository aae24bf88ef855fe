"""Planning in flight runs beside the stream, not in its way."""

import asyncio
import os
import pickle
import signal
import time

import pytest

from fleet.planning import PlanningProcess
from planner.errors import SeparationError


def interpreted_work(n: int) -> int:
    """Half a second of Python bytecode for n = 10 million, as an interpreted planner kernel."""
    total = 0
    for i in range(n):
        total += i
    return total


async def _ticks_while(call, period_s: float = 0.05) -> tuple[object, float]:
    """The answer of ``call`` and the longest gap of a 20 Hz loop ticking meanwhile, which
    gives up the interpreter's lock 100 times a tick, as the stream's MAVSDK calls do (with the
    work in a thread of this process, the worst gap was 0.6 s)."""
    task = asyncio.ensure_future(call)
    gaps, last = [], time.perf_counter()
    while not task.done():
        for _ in range(100):
            time.sleep(0)
        await asyncio.sleep(period_s)
        now = time.perf_counter()
        gaps.append(now - last)
        last = now
    return await task, max(gaps)


def test_planning_runs_in_another_process_and_the_stream_keeps_ticking():
    async def main():
        planning = PlanningProcess()
        planning.start()
        try:
            assert await planning.run(os.getpid) != os.getpid()
            answer, worst_gap_s = await _ticks_while(planning.run(interpreted_work, 10_000_000))
            assert answer == sum(range(10_000_000))
            assert worst_gap_s < 0.25, f"the loop stalled {worst_gap_s:.2f} s while planning ran"
            with pytest.raises(ValueError, match="invalid literal"):
                await planning.run(int, "x")
        finally:
            planning.close()

    asyncio.run(main())


def test_ctrl_c_does_not_end_the_planner_and_a_planner_gone_is_replaced():
    """Ctrl-C reaches the whole process group and asks for the way down, which the planning
    process must then plan; a planning process killed still leaves every call answered."""

    async def main():
        planning = PlanningProcess()
        try:
            pid = await planning.run(os.getpid)
            os.kill(pid, signal.SIGINT)
            await asyncio.sleep(0.2)
            assert await planning.run(os.getpid) == pid
            os.kill(pid, signal.SIGKILL)
            await asyncio.sleep(0.2)
            assert await planning.run(abs, -3) == 3  # (in this process, while a new one starts)
            assert await planning.run(os.getpid) not in (pid, os.getpid())
        finally:
            planning.close()

    asyncio.run(main())


def test_a_refusal_crosses_the_process_boundary_as_itself():
    error = pickle.loads(pickle.dumps(SeparationError("the way down passes 0.71 m from a held drone")))
    assert type(error) is SeparationError and str(error) == "the way down passes 0.71 m from a held drone"
