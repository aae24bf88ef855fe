"""Spares taking over mid-show: holes found, spares chosen and sent in on certified ways.

A hole is a show slot nobody flies in good standing (its drone held, landed or lost). The spares
standing by are assigned to the holes optimally on time to get there (``planner.insertion``),
each way in certified against everyone's plan, the ways already flown off it and the columns of
drones out of control; at its join time the spare is the hole's own path, lights and all.
``SpareSwaps`` is part of ``Fleet`` (fleet/show_runner.py), on its sessions, legs and record.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from fleet import ways_out
from fleet.alerts import Alert
from fleet.clock import Leg
from fleet.held_drones import END_LEAD_S
from planner.errors import SeparationError
from planner.geofence import required_margin_m
from planner.insertion import WAIT_APART, Way, plan_aloft, plan_insertion, side_lanes_x, waiting_spots
from planner.show import TAKEOFF_SPEED_MPS
from planner.trajectory import HoldStage, Trajectory

#: A spare sets off this long (at least) after it is chosen: planning, arming, PX4's spool-up.
SPARE_LEAD_S = 4.0
#: One waiting aloft is armed and in OFFBOARD already: planning, and the setpoints' way there.
ALOFT_LEAD_S = 1.0
#: A spare's lead is at least this many times the last way in's planning (it grows with the show
#: and with how busy the machine is: 2 s for 43 drones beside the flight here), so the show does
#: not move on past its start while it is planned.
PLANNING_LEAD = 1.5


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
            self._vetoed.discard(self.slot[k])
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
            holes = [j for j in self._holes() if self._wants_spare(j)]
            if not holes or rate != 1.0:  # paused or slowing: spares go when the show runs again
                return 0
            idle = self._idle_spares()
            spots = self._last_seen_m(idle)
            order = self._assign_spares(holes, spots, tau, t)
            return await self._send_in_turn(order, lambda r, j: self.send_spare(idle[r], j, t))

    async def keep_hole(self, sysid: int) -> bool:
        """The operator's veto: no spare for the slot this drone flies or flew (until a ``swap``
        asks for one). A spare already sent there that has not set off is called off, a spare
        again where it waits (``stand_down``); one on its way in joins. False if the drone never
        flew a slot."""
        k = self._index(sysid)
        slot = self.slot.get(k, self._left.get(k))
        if slot is None:
            return False
        self._vetoed.add(slot)
        self._wanted.discard(slot)
        self._event(self.clock.elapsed() if self.t0 is not None else 0.0, f"keep slot {slot + 1} empty: no spare goes")
        self.call_off_spare(slot)
        return True

    def call_off_spare(self, slot: int) -> None:
        """A spare sent to ``slot`` that has not yet set off stays where it waits (``stand_down``)."""
        t = self.clock.elapsed() if self.t0 is not None else 0.0
        for q, way in list(self.ways.items()):
            if way.kind != "join" or self.slot.get(q) != slot:
                continue
            if self.leg.state(t)[0] < way.tau_offset_s:
                self.stand_down(q)
                self._event(
                    t, f"keep slot {slot + 1} empty: spare {self.sessions[q].sysid} called off before it set off"
                )
            else:
                self._event(t, f"keep slot {slot + 1} empty: spare {self.sessions[q].sysid} is on its way in; it joins")

    async def send_spares_aloft(self, elsewhere: tuple[Way, ...] = ()) -> tuple[Way, ...]:
        """Before the start: each spare standing by whose way aloft is certified (against every
        slot's plan, the spares already aloft and ``elsewhere``: other GCS workers' spares aloft)
        flies it with the show; one whose way is not stays on the ground, a spare still. Returns
        the ways aloft."""
        limits, show = self.show.limits, self.show
        climb = replace(limits, v_z_mps=min(limits.v_z_mps, TAKEOFF_SPEED_MPS))  # as the show takes off
        landing = float(show.trajectory.starts_s[-2])  # the show's own landing, its last stage
        holds = [(p.start_s, p.end_s) for p in show.phases if p.kind == "hold"]
        fence, room = show.geofence, required_margin_m(limits)  # (the in-flight fence's room at show speeds)
        spots = await self.planning.run(
            waiting_spots, show.trajectory, holds, limits.min_separation_m, show.staging_lift_m, fence, room
        )
        ready = set(self._idle_spares())
        ways: list[Way] = list(elsewhere)
        behind, above = [], []
        standing = [k for k in self.spares if k in ready]
        sides = await self.planning.run(side_lanes_x, show.trajectory, limits.min_separation_m)
        # The rearmost first: those in front of it rise higher, to pass over its spot.
        for k in sorted(standing, key=lambda k: -self._last_seen_m([k])[0][1]):
            spot = self._last_seen_m([k])[0]
            args = (show.trajectory, spot, show.staging_lift_m, landing, limits, climb)
            # The first waiting spots behind the show that no spare aloft has taken (here, or in
            # another GCS worker), straight back or round the formations' nearer end; else the
            # staging layer above its own spot.
            taken = np.array([w.trajectory.evaluate(landing)[0] for w in ways]).reshape(-1, 3)
            free = [w for w in spots if np.linalg.norm(taken - w, axis=1).min(initial=np.inf) > limits.min_separation_m]
            rise = WAIT_APART * limits.min_separation_m * len(behind)
            aloft = None
            side = min(sides, key=lambda x: abs(x - spot[0]))
            tries = [(wait, via) for wait in free[:2] for via in (None, side)] + [(None, None)]
            for wait, via in tries:
                try:
                    aloft = await self.planning.run(
                        plan_aloft, *args, limits.top_speed_mps, tuple(ways), wait, rise, fence, room, via
                    )
                    break
                except SeparationError as exc:
                    why = exc
            if aloft is None:
                self._event(0.0, f"spare {self.sessions[k].sysid} stays on the ground: {why}")
                continue
            ways.append(aloft.way)
            self.aloft[k] = Leg(aloft.way.trajectory, kind="aloft")
            (above if wait is None else behind).append(str(self.sessions[k].sysid))
        if behind:
            self._event(0.0, f"spares {', '.join(behind)} wait aloft, dark, behind the show at its formations' height")
        if above:
            self._event(0.0, f"spares {', '.join(above)} wait aloft, dark at the staging layer above their spots")
        return tuple(ways[len(elsewhere) :])

    def hovering_at_stop(self) -> np.ndarray:
        """Where the spares waiting aloft, and held drones flying out, stand once the paused leg
        has stopped them (they are on show time): they hover there through a way down, and land
        after it."""
        stop_t = ways_out.stop_time(self.leg)
        legs = [*self.aloft.values(), *self.exits.values()]
        return np.array([w.positions(stop_t, [0])[0] for w in legs]).reshape(-1, 3)

    def stand_down(self, k: int) -> None:
        """A spare sent that has not set off is a spare again: back to waiting aloft if it was,
        else it lands where it stands."""
        way = self.ways.pop(k)
        self.slot.pop(k, None)
        if way.previous is not None and way.previous.kind == "aloft":
            aloft = replace(way.previous, slot_rows=None)
            if self.leg.kind == "show":  # on the show's time as it is now (paused, say)
                aloft = replace(aloft, start_s=self.leg.start_s, warp=self.leg.warp)
            self.aloft[k] = aloft
        else:
            self._spawn(self.sessions[k].action.land())

    def keepouts(self, but: int | None = None) -> tuple[tuple[Way, ...], np.ndarray]:
        """What a spare's way in must keep clear of besides the show's plan: the ways out and in
        on show time (a held drone's way out further, as where it is is in doubt), held drones
        hovering to the show's end (where they are, by the held clearance: they land after the
        others) and lost ones (near their last setpoint, by what the show keeps from them), and
        the columns of the other drones out of control (held off their plan, or lost), but held
        drone ``but``'s."""
        sep, name = self.show.limits.min_separation_m, lambda k: self.sessions[k].sysid
        lost = [q for q in self.slot if self.sessions[q].sysid in self.lost]
        hovering = [q for q in self.hovering_held() if q in self._hovering and q != but]
        held = [c for q, c in self.held.items() if q != but and q not in hovering]
        columns = np.array([*held, *self._last_seen_m(lost)]).reshape(-1, 3)
        ways = [
            Way(w.tau_offset_s, w.trajectory, before=_aloft_way(w), label=f"drone {name(k)}'s way {_way_kind(w)}")
            for k, w in self.ways.items()
            if w.tau_offset_s > 0
        ]
        ways += [
            Way(w.tau_offset_s, w.trajectory, self.exit_margin_m(k), label=f"held drone {name(k)}'s way out")
            for k, w in self.exits.items()
        ]
        ways += [_hovering_way(self.held[q], self.held_apart_m([q]), sep, f"held drone {name(q)}") for q in hovering]
        ways += [_hovering_way(*self._lost_at[q], sep, f"lost drone {name(q)}") for q in lost if q in self._lost_at]
        ways += [Way(0.0, w.trajectory, label=f"spare {name(k)} aloft") for k, w in self.aloft.items()]
        return tuple(ways), columns

    def give_up_slot(self, slot: int) -> None:
        """A spare takes ``slot`` over: its lost drone is out of the show, its column kept clear."""
        for q in [q for q, j in self.slot.items() if j == slot and self.sessions[q].sysid in self.lost]:
            self.held[q] = self._last_seen_m([q])[0]
            self._left[q] = self.slot.pop(q)

    async def send_spare(self, k: int, slot: int, t: float, elsewhere: tuple | None = None) -> bool:
        """Plan spare ``k``'s way in to ``slot`` from where it stands and fly it; ``elsewhere``:
        the keepouts of other GCS workers' drones (``keepouts``). False if it is not sent (the
        hole's alert says why, or a way down began while it was chosen)."""
        if self.leg.kind != "show":  # (a GCS worker's coordinator chose it before the way down came)
            return False
        s, limits, aloft = self.sessions[k], self.show.limits, self.aloft.get(k)
        tau = self.leg.state(t)[0]
        ready_s = 0.1 if aloft is not None else s.spoolup_s + 0.5
        lead = ALOFT_LEAD_S if aloft is not None else max(SPARE_LEAD_S, s.spoolup_s + SPARE_LEAD_S / 2)
        lead = max(lead, PLANNING_LEAD * self.insertion_planned_s + ready_s)
        # One aloft sets off from where its way there has it then, moving as it is (on show time).
        if aloft is None:
            start = [self._last_seen_m([k])[0], None, None]
        else:
            start = [aloft.trajectory.evaluate(min(tau + lead, aloft.trajectory.duration_s), d)[0] for d in (0, 1, 2)]
        ways, columns = self.keepouts()
        ways = tuple(w for w in ways if aloft is None or w.trajectory is not aloft.trajectory)  # (not itself)
        if elsewhere is not None:
            ways, columns = ways + tuple(elsewhere[0]), np.vstack([columns, elsewhere[1]])
        others = np.array([j for j in range(self.show.drones) if j != slot])
        speed = limits.top_speed_mps
        args = (self.leg.trajectory, slot, start[0], tau + lead, others, limits, speed, self.show.staging_lift_m)
        started = time.perf_counter()
        try:
            ins = await self.planning.run(
                plan_insertion, *args, ways=ways, columns_m=columns, until_tau_s=self.air_end_tau_s - END_LEAD_S,
                start_vel_mps=start[1], start_acc_mps2=start[2],
            )  # fmt: skip
        except SeparationError as exc:
            self._tell_hole(t, slot, f"spare {s.sysid} refused: {exc}")
            return False
        finally:
            self.insertion_planned_s = time.perf_counter() - started
        now_tau, rate, _ = self.leg.state(self.clock.elapsed())
        if self.leg.kind != "show" or rate != 1.0 or now_tau > ins.depart_tau_s - ready_s:
            self._tell_hole(
                t,
                slot,
                f"spare {s.sysid}: the show moved on while its way in was planned ({self.insertion_planned_s:.1f} s); "
                "it is planned again with more lead",
            )
            return False
        self.give_up_slot(slot)
        waiting = Leg(Trajectory((HoldStage("spare waits", start[0][None], 0.0),)), slot_rows=np.array([slot]))
        if aloft is not None:  # it flies its way aloft until it sets off
            waiting = replace(self.aloft.pop(k), slot_rows=np.array([slot]))
        leg = self.leg
        self.ways[k] = Leg(
            ins.trajectory, leg.start_s, leg.warp, slot_rows=np.array([slot]), kind="join",
            previous=waiting, tau_offset_s=ins.depart_tau_s,
        )  # fmt: skip
        self.slot[k] = slot
        self._told.pop(slot, None)
        detail = (
            f"spare for slot {slot + 1}: way in certified {ins.min_distance_m:.2f} m from everyone "
            f"(planned in {self.insertion_planned_s:.2f} s), joins at show time {ins.join_tau_s:.1f} s"
        )
        self.record.alerts.append(Alert("spare_sent", detail, t, s.sysid))
        if aloft is not None:
            return True  # armed and in OFFBOARD already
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


def _aloft_way(leg: Leg) -> Way | None:
    """The way aloft a spare sent in flies until it sets off (None: it stands where it waits)."""
    previous = leg.previous
    return (
        Way(0.0, previous.trajectory)
        if leg.kind == "join" and previous is not None and previous.kind == "aloft"
        else None
    )


def _way_kind(leg: Leg) -> str:
    return "in" if leg.kind == "join" else "out"


def _hovering_way(point_m: np.ndarray, apart_m: float, separation_m: float, label: str) -> Way:
    """A drone out of control hovering at ``point_m``, to be kept ``apart_m`` from (at least the
    separation)."""
    hovers = Trajectory((HoldStage("drone out of control hovers", np.asarray(point_m, float)[None], 0.0),))
    return Way(0.0, hovers, max(apart_m - separation_m, 0.0), label=label)
