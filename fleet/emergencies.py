"""The ways off the plan: pause and resume, abort to the ground, one drone out, PX4's own Hold
and Return. Each way is certified before it is flown (``fleet.ways_out``, ``planner.descent``,
``planner.leaving``); a way that cannot be is refused with why, and the drones stay on the plan
(a blocked way down is tried again as the drones in its way move). ``Emergencies`` is part of
``Fleet`` (fleet/show_runner.py), on its sessions, legs and record.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np

from fleet import ways_out
from fleet.alerts import Alert
from fleet.clock import Leg
from planner.errors import SeparationError
from planner.leaving import plan_exit

#: A refused way down is planned again this often (s) while the drones hold on the plan.
ABORT_RETRY_S = 1.0
#: A way out is planned from this far ahead in show time (s): planning it takes a tenth of that.
EXIT_PLAN_LEAD_S = 1.0


class Emergencies:
    async def pause(self) -> bool:
        """Slow the show clock to a stop: every drone stops on its certified path, within the
        show's acceleration and jerk limits. False if already paused or not started."""
        return self.t0 is not None and self._apply(ways_out.paused(self.leg, self.show, self.clock.elapsed()))

    async def resume(self) -> bool:
        """Speed the show clock up again from a pause; holes left meanwhile get their spares once
        it runs at full speed. False if not paused (or on the way down)."""
        if self.t0 is None or not self._apply(ways_out.resumed(self.leg, self.show, self.clock.elapsed())):
            return False
        self._spawn(self._refill_at_full_speed())
        return True

    async def _refill_at_full_speed(self) -> None:
        ramp = self.leg.warp.ramps[-1]  # the resume's, ending at full speed
        await self.clock.sleep(self.leg.start_s + ramp.t1_s - self.clock.elapsed() + 0.1)
        await self.refill()

    def _apply(self, change: tuple[Leg, str] | None) -> bool:
        if change is None:
            return False
        self.fly_leg(change[0])
        self._event(self.clock.elapsed(), change[1])
        return True

    async def abort_to_ground(self, why: str = "abort") -> bool:
        """The default emergency (Ctrl-C in ``dls fly``): stop on the plan, then fly the certified
        way down (``planner.descent``) to the ground slots; the stream ends when all are down and
        ``finish`` disarms them. If no certified way is found the drones stay paused, at rest and
        apart on the plan, and the event says so. False if already on the way down. ``why``
        heads its events: "end" for the show's own end flown clear of drones taken out."""
        if not self.whole_fleet:  # a GCS worker: its coordinator plans it for every worker's drones
            if not self._refused and self.t0 is not None and self.leg.kind == "show":
                self._refused = True  # (asked once; its held drones are tried meanwhile, as below)
                self._raise(
                    Alert("abort_asked", f"{why}: the way down is asked of the coordinator", self.clock.elapsed())
                )
                self._spawn(self._retry_abort(why))
            return False
        async with self._aborting:  # one way down, however many ask for it at once
            return await self._abort_to_ground(why)

    async def _abort_to_ground(self, why: str) -> bool:
        if self.t0 is None or self.leg.kind == "abort":
            return False
        await self.pause()
        t = self.clock.elapsed()
        exiting_m, on_clock, called_off = self.stop_exits()
        for sysid in called_off:
            self._event(t, f"land {sysid}: called off by the abort; it comes down with everyone")
        lost = {k for k in self.slot if self.sessions[k].sysid in self.lost}
        # Drones on a way out on the clock (asked while paused) go on; those whose link is lost,
        # and those held off their plan coming down or not heard, are obstacles, their columns
        # kept clear; those hovering in Hold, spares aloft and held drones flying out (stopped by the
        # pause) are kept clear of where they are, and land after.
        descending = sorted(j for k, j in self.slot.items() if j not in on_clock and k not in lost)
        if not descending:  # every drone left is held off its plan, lost or on its way out
            self._refused = False  # nothing to plan, so nothing to try again
            self._event(t, f"{why}: no drone left on the plan; those held off it come straight down")
            for k in list(self.held):
                self._spawn(self._bring_down_held(k, t))
            return False
        hovering = self.hovering_held()
        falling = [self.held[k] for k in self.held if k not in hovering]
        lost_m = np.vstack([self._last_seen_m(sorted(lost)), *falling]).reshape(-1, 3)
        reach_m = [*(self._flown_on_m(k) for k in sorted(lost)), *(0.0 for _ in falling)]
        held_m = np.vstack([np.array([self.held[k] for k in hovering]).reshape(-1, 3), self.hovering_at_stop()])
        started = time.perf_counter()
        try:
            change = await self.planning.run(
                ways_out.way_down,
                self.leg,
                self.show,
                descending,
                t + 0.1,
                lost_m,
                exiting_m,
                held_m,
                why,
                self.held_apart_m([*hovering, *self.aloft, *self.exits]),
                np.array(reach_m),
            )
        except SeparationError as exc:
            if not self._refused:  # said once; tried again as the drones in the way move
                self._refused = True
                self._event(t, f"{why}: no certified way down ({exc}); holding on the plan, trying again")
                detail = f"no certified way down ({exc}): every drone holds on the plan; land or wait"
                self.record.alerts.append(Alert("abort_blocked", detail, t))
                self._spawn(self._retry_abort(why))
            return False
        self._refused = False
        self.fly_leg(change[0])
        self._event(t, f"{change[1]} (planned in {time.perf_counter() - started:.2f} s)")
        return True

    async def _retry_abort(self, why: str) -> None:
        """A refused way down is planned again every ABORT_RETRY_S while the drones hold on the
        plan: a held drone landing (its column is checked again against the stopped plan), or a
        lost one heard again, may clear the way. (A GCS worker tries its held drones until its
        coordinator's way down comes; the coordinator plans that again itself.)"""
        while self._refused and self.leg.kind == "show" and not self._abort.is_set():
            await self.clock.sleep(ABORT_RETRY_S)
            for k in [k for k in self.held if k not in self._landing]:
                await self._bring_down_held(k, self.clock.elapsed(), abort=False)
            if self.whole_fleet:
                await self.abort_to_ground(why)

    def stop_exits(self) -> tuple[dict[int, np.ndarray], set[int], list[int]]:
        """Before a way down (the leg paused): a way out on show time stops with everyone, so one
        not begun by then is called off (its drone comes down with the others) and one begun
        comes down from where it stops on it. Returns those stop positions by slot, the slots on
        a way out on the clock (asked while paused), which go on, and the drones called off."""
        stop_t = ways_out.stop_time(self.leg)
        stop_tau = self.leg.state(stop_t)[0]
        called_off = []
        for k in [k for k, way in self.ways.items() if way.tau_offset_s > stop_tau]:
            if self.ways[k].kind == "join":  # a spare not yet set off stays where it waits
                self.stand_down(k)
            else:
                self.ways.pop(k)
                called_off.append(k)
        exiting = {self.slot[k]: leg for k, leg in self.ways.items() if leg.tau_offset_s > 0}
        on_clock = {self.slot[k] for k, leg in self.ways.items() if leg.tau_offset_s == 0}
        stops = {j: leg.positions(stop_t, [j])[0] for j, leg in exiting.items()}
        return stops, on_clock, [self.sessions[k].sysid for k in called_off]

    async def hold_all(self) -> None:
        self._abort.set()
        await asyncio.gather(*(s.action.hold() for s in self.sessions), return_exceptions=True)

    async def return_all(self) -> None:
        self._abort.set()
        await asyncio.gather(*(s.action.return_to_launch() for s in self.sessions), return_exceptions=True)

    async def land_one(self, sysid: int) -> bool:
        """Take one drone out of the show on a certified way out (``planner.leaving``): it
        finishes its move, goes dark, leaves the formation away from the audience and lands
        behind it; the stream lands it for good once down. If no clear way is found it stays on
        its plan (False, and the event says why). Before the show or on a way down it lands
        where it is."""
        k = self._index(sysid)
        s = self.sessions[k]
        leg, t = self.leg, self.clock.elapsed() if self.t0 is not None else 0.0
        if k in self.ways:
            return True
        if self.t0 is None or leg.kind != "show" or k not in self.slot:
            self.slot.pop(k, None)
            self.aloft.pop(k, None)
            await s.action.land()
            return True
        slot = self.slot[k]
        tau, rate, _ = leg.state(t)
        others = np.array([j for j in range(self.show.drones) if j != slot])  # everyone else, to be safe
        speed = self.show.limits.top_speed_mps
        # It leaves at its next rest from a moment the planning will not outlast (paused, it is at rest now).
        ask = max(tau, 0.0) + (EXIT_PLAN_LEAD_S if rate > 0.0 else 0.0)
        try:
            ways, columns = self.keepouts()
            args = (leg.trajectory, slot, ask, others, self.show.limits, speed, ways + self.aloft_elsewhere, columns)
            out = await self.planning.run(plan_exit, *args)
        except SeparationError as exc:
            self._event(t, f"land {sysid}: refused, it stays on its plan ({exc})")
            return False
        if k in self.ways:  # asked twice: the first way out stands
            return True
        if self.leg is not leg or k not in self.slot or leg.state(self.clock.elapsed())[0] > out.leave_tau_s:
            self._event(t, f"land {sysid}: the show moved on while its way out was planned; it stays on its plan")
            return False
        at = leg.warp.time_at(out.leave_tau_s)
        begin = self.clock.elapsed() if rate == 0.0 or at is None else leg.start_s + at  # (paused: it stands still)
        if rate == 0.0:  # paused: it leaves now, on the clock
            self.ways[k] = Leg(out.trajectory, begin, slot_rows=np.array([slot]), kind="leave", previous=leg)
        else:  # on the show's own clock: a pause or resume slows its way out with everyone's
            self.ways[k] = Leg(
                out.trajectory,
                leg.start_s,
                leg.warp,
                slot_rows=np.array([slot]),
                kind="leave",
                previous=leg,
                tau_offset_s=out.leave_tau_s,
            )
        self._event(
            t,
            f"land {sysid}: leaves the show at t={begin:.1f} s on a way out certified "
            f"{out.min_distance_m:.2f} m from everyone, down after {out.duration_s:.1f} s",
        )
        return True

    async def _land_the_left(self, t: float) -> None:
        """Drones whose way out has ended stand on the ground: land (disarm) them, out of the show;
        the hole each leaves is refilled."""
        done = [k for k, leg in self.ways.items() if leg.kind != "join" and leg.ended(t, hold_s=0.5)]
        out = [k for k, leg in self.exits.items() if leg.ended(t, hold_s=0.5)]  # (held drones, flown out)
        for k in done:
            del self.ways[k]
            if k in self.slot:
                self._left[k] = self.slot.pop(k)
        for k in out:
            del self.exits[k]
        for k in [*done, *out]:
            await self.sessions[k].action.land()
        if done:
            self._spawn(self.refill())

    # --- spares: a drone taken out mid-show is replaced on a certified way in ----------------------
