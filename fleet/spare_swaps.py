"""Spares taking over mid-show: holes found, spares chosen and sent in on certified ways.

A hole is a show slot nobody flies in good standing (its drone held, landed or lost). The spares
standing by are assigned to the holes optimally on time to get there (``planner.insertion``),
each way in certified against everyone's plan, the ways already flown off it and the columns of
drones out of control; at its join time the spare is the hole's own path, lights and all.
``SpareSwaps`` is part of ``Fleet`` (fleet/show_runner.py), on its sessions, legs and record.
"""

from __future__ import annotations

import asyncio
import time
from functools import partial

import numpy as np

from fleet.alerts import Alert
from fleet.clock import Leg
from planner.errors import SeparationError
from planner.insertion import Way, plan_insertion
from planner.trajectory import HoldStage, Trajectory

#: A spare sets off this long (at least) after it is chosen: planning, arming, PX4's spool-up.
SPARE_LEAD_S = 4.0


class SpareSwaps:
    def _holes(self) -> list[int]:
        """Show slots nobody flies in good standing: their drone held, landed or lost."""
        flown = {j for k, j in self.slot.items() if self.sessions[k].sysid not in self.lost}
        return [j for j in range(self.show.drones) if j not in flown]

    async def swap(self, sysid: int) -> bool:
        """The operator's swap (also with ``--no-auto-swap``): the drone leaves on its certified
        way out, and a spare takes its slot once it is out; a lost drone's slot is taken over at
        once. False if it cannot leave (the event says why)."""
        k = self._index(sysid)
        if k in self.slot:
            self._wanted.add(self.slot[k])
        if sysid in self.lost:
            self._spawn(self.refill())
            return True
        return await self.land_one(sysid)

    async def refill(self) -> int:
        """Send spares to the holes (with ``auto_swap`` off, those the operator asked for): the
        optimal choice of spare for each (time to get there), each way in certified against
        everyone's plan, the ways already flown off it and the columns of drones out of control;
        a hole whose drone is lost is taken over, the lost drone's column kept clear. Holes that
        stay are told once with why. Returns how many spares were sent."""
        async with self._swapping:
            if not self.spares or self.t0 is None or self.leg.kind != "show":
                return 0
            t = self.clock.elapsed()
            tau, rate, _ = self.leg.state(t)
            holes = [j for j in self._holes() if self.auto_swap or j in self._wanted]
            if not holes or rate != 1.0:  # paused or slowing: spares go when the show runs again
                return 0
            idle = self._idle_spares()
            spots = self._last_seen_m(idle)
            choice = self._assign_spares(holes, spots, tau, t)
            sent = 0
            for j, r in sorted(choice.items()):
                sent += await self.send_spare(idle[r], j, t)
            return sent

    def keepouts(self) -> tuple[tuple[Way, ...], np.ndarray]:
        """What a spare's way in must keep clear of besides the show's plan: the ways out and in
        on show time, and the columns of drones out of control (held off their plan, or lost)."""
        lost = [q for q in self.slot if self.sessions[q].sysid in self.lost]
        columns = np.array([*self.held.values(), *self._last_seen_m(lost)]).reshape(-1, 3)
        return tuple(Way(w.tau_offset_s, w.trajectory) for w in self.ways.values() if w.tau_offset_s > 0), columns

    def give_up_slot(self, slot: int) -> None:
        """A spare takes ``slot`` over: its lost drone is out of the show, its column kept clear."""
        for q in [q for q, j in self.slot.items() if j == slot and self.sessions[q].sysid in self.lost]:
            self.held[q] = self._last_seen_m([q])[0]
            self.slot.pop(q)

    async def send_spare(self, k: int, slot: int, t: float, elsewhere: tuple | None = None) -> bool:
        """Plan spare ``k``'s way in to ``slot`` from where it stands and fly it; ``elsewhere``:
        the keepouts of other GCS workers' drones (``keepouts``). False if it is not sent (the
        hole's alert says why)."""
        s, limits, spot_m = self.sessions[k], self.show.limits, self._last_seen_m([k])[0]
        tau = self.leg.state(t)[0]
        lead = max(SPARE_LEAD_S, s.spoolup_s + SPARE_LEAD_S / 2)
        ways, columns = self.keepouts()
        if elsewhere is not None:
            ways, columns = ways + tuple(elsewhere[0]), np.vstack([columns, elsewhere[1]])
        others = np.array([j for j in range(self.show.drones) if j != slot])
        speed = limits.top_speed_mps
        args = (self.leg.trajectory, slot, spot_m, tau + lead, others, limits, speed, self.show.staging_lift_m)
        started = time.perf_counter()
        try:
            ins = await asyncio.get_running_loop().run_in_executor(
                None, partial(plan_insertion, *args, ways=ways, columns_m=columns, until_tau_s=self.air_end_tau_s)
            )
        except SeparationError as exc:
            self._tell_hole(t, slot, f"spare {s.sysid} refused: {exc}")
            return False
        now_tau, rate, _ = self.leg.state(self.clock.elapsed())
        if self.leg.kind != "show" or rate != 1.0 or now_tau > ins.depart_tau_s - s.spoolup_s - 0.5:
            self._tell_hole(t, slot, f"spare {s.sysid}: the show moved on while its way in was planned")
            return False
        self.give_up_slot(slot)
        waiting = Leg(Trajectory((HoldStage("spare waits", spot_m[None], 0.0),)), slot_rows=np.array([slot]))
        leg = self.leg
        self.ways[k] = Leg(
            ins.trajectory, leg.start_s, leg.warp, slot_rows=np.array([slot]), kind="join",
            previous=waiting, tau_offset_s=ins.depart_tau_s,
        )  # fmt: skip
        self.slot[k] = slot
        self._told.discard(slot)
        detail = (
            f"spare for slot {slot + 1}: way in certified {ins.min_distance_m:.2f} m from everyone "
            f"(planned in {time.perf_counter() - started:.2f} s), joins at show time {ins.join_tau_s:.1f} s"
        )
        self.record.alerts.append(Alert("spare_sent", detail, t, s.sysid))
        try:
            pos, vel, acc = self._local_setpoints([k], self.clock.elapsed())
            s.setpoint_now(pos[0], vel[0], acc[0])
            await s.action.arm()
            await s.start_offboard()
        except Exception as exc:  # MAVSDK's ActionError, OffboardError: the spare stays down
            self.ways.pop(k, None)
            self.slot.pop(k, None)
            self._spent.add(k)
            self._spawn(s.action.land())
            self._tell_hole(t, slot, f"spare {s.sysid} could not take off ({exc})")
            return False
        return True

    def _hand_over(self, t: float) -> None:
        """A spare at its join time flies the hole's own path from now on, lights and all."""
        for k, w in list(self.ways.items()):
            if w.kind == "join" and w.state(t)[0] >= w.trajectory.duration_s:
                del self.ways[k]
                self.record.alerts.append(
                    Alert("spare_joined", f"joined slot {self.slot[k] + 1}", t, self.sessions[k].sysid)
                )
