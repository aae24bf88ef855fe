"""The light test before a show: every light through red, green, blue, white and off, read back.

An actuator light (fleet/lights.py) is checked against the outputs PX4 reports
(ACTUATOR_OUTPUT_STATUS): each drone whose light did not follow is named, with what it showed.
``LightTest`` is part of ``Fleet`` (fleet/show_runner.py), on its sessions, lights and clock.
"""

from __future__ import annotations

import asyncio

import numpy as np

from fleet.lights import TOLERANCE_LEVELS
from fleet.session import Session
from planner.errors import InputError

#: The light test's colours and how long each shows.
LIGHT_TEST_COLOURS = ((255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255), (0, 0, 0))
LIGHT_TEST_STEP_S = 1.0
#: How many report periods past a light test step a drone's outputs may take to show its colour.
LIGHT_READBACK_PERIODS = 8


def check_light_test(sysids: list[int] | None, known: set[int]) -> None:
    """A light test's drones must be connected ones (none named: every drone)."""
    if missing := sorted(set(sysids or ()) - known):
        raise InputError(f"light test: no connected drone has system id {missing[0]}; give ids the fleet has")


def light_test_note(tested: int, problems: list[str]) -> str:
    """The flight record's line for a light test."""
    outcome = f"{len(problems)} did not follow" if problems else "every light checked followed"
    return f"light test: {tested} drones, red green blue white off; {outcome}"


class LightTest:
    async def light_test(self, sysids: list[int] | None = None, step_s: float = LIGHT_TEST_STEP_S) -> list[str]:
        """Before the show: red, green, blue, white, then off on the chosen drones' lights (every
        drone without ``sysids``), ``step_s`` each. An actuator light is read back from the
        outputs PX4 reports; the problems name each drone whose light did not follow."""
        if self.t0 is not None:
            raise InputError("light test: only on the ground before the show starts")
        known = {s.sysid: s for s in self.sessions}
        check_light_test(sysids, set(known))
        chosen = [known[i] for i in sysids] if sysids else self.sessions
        wrong: dict[int, str] = {}
        for rgb in LIGHT_TEST_COLOURS:
            sent = self.clock.real()
            for s in chosen:
                s.light_now(self.lights.channel(s.sysid), rgb)
            await asyncio.sleep(step_s)
            checked = [
                s
                for s in chosen
                if s.sysid not in wrong and (c := self.lights.channel(s.sysid)).kind == "actuator" and c.feedback_hz > 0
            ]
            wrong |= await self._read_back_light(checked, rgb, sent)
        problems = [f"drone {sysid}: light test: {why}" for sysid, why in sorted(wrong.items())]
        self.record.events.append(light_test_note(len(chosen), problems))
        return problems

    async def _read_back_light(self, sessions: list[Session], rgb: tuple[int, int, int], sent: float) -> dict[int, str]:
        """Wait for each drone's outputs, as PX4 reports them after ``sent``, to show ``rgb``: until
        a few report periods have passed (a loaded link or GCS delays reports, it does not make
        the light wrong). Returns why for each drone whose light did not follow."""
        period_s = max((1.0 / self.lights.channel(s.sysid).feedback_hz for s in sessions), default=0.0)
        deadline = self.clock.deadline(LIGHT_READBACK_PERIODS * period_s)
        waiting = {s.sysid: s for s in sessions}
        shown: dict[int, np.ndarray] = {}
        while waiting:
            for sysid, s in list(waiting.items()):
                channel = self.lights.channel(sysid)
                outputs = s.light_outputs_us(channel, sent)
                if outputs is not None:
                    shown[sysid] = channel.levels(outputs, *s.light_range_us)
                    if np.abs(shown[sysid] - rgb).max() <= TOLERANCE_LEVELS:
                        del waiting[sysid]
            if not waiting or deadline.passed():
                break
            await asyncio.sleep(min(0.05, period_s))
        return {
            sysid: (
                f"showed {tuple(int(x) for x in np.rint(shown[sysid]))} for {rgb}; check the outputs' wiring "
                "and functions, and that COM_PREARM_MODE is 2 (lights live on the ground)"
                if sysid in shown
                else "PX4 reported no outputs (ACTUATOR_OUTPUT_STATUS) to check it by"
            )
            for sysid in waiting
        }
