"""Drones held off their plan (taken out by a geofence layer, or a pilot's switch) and drones
whose link is lost: obstacles the rest of the show keeps clear of. A held drone comes straight
down once its column is clear, hovering where it is until then; one falling is past stopping; a
lost one hovers near its last setpoint. The show's return is flown clear of them all.
``HeldDrones`` is part of ``Fleet`` (fleet/show_runner.py), on its sessions, legs and record.
"""

from __future__ import annotations

import numpy as np

from fleet.alerts import LINK_ALERT_S
from fleet.bubbles import HARD_CLEARANCE_M, bubble_radius_m, held_clearance_m
from fleet.clock import Leg
from fleet.session import SHOW_PARAMS_FLOAT
from planner.errors import SeparationError
from planner.leaving import (
    crowding,
    descent_clearance_m,
    hover_clearance_m,
    plan_held_descent,
    plan_held_exit,
)
from planner.limits import Limits

#: A drone held off its plan: time for PX4's Hold to stop it, and PX4's landing speed (MPC_LAND_SPEED)
#: that bounds how long its column must stay clear.
HOLD_STOP_S = 1.5
LAND_SPEED_MPS = 0.7
#: From the landing command to PX4 descending (the command's round trip, the mode change), at most.
LAND_LAG_S = 1.0
#: A held drone going down faster than this (m/s) is falling, past stopping: PX4 descends at 1.5 at most.
FALLING_MPS = 3.0
#: The show's end flown clear of drones taken out stops this long (show time) before its return.
END_LEAD_S = 1.0
#: A held drone flying out hovers this long (show time) first: its way planned, OFFBOARD again.
EXIT_LEAD_S = 1.5
#: Why a held drone's way out planned is not flown when planning it outlasted its lead.
MOVED_ON = "the show moved on while its way out was planned"
#: A held drone's way out refused is planned again this often (s) while it hovers.
EXIT_RETRY_S = 2.0
#: At most this many drones leave the show to make way for one drone out of control hovering
#: near their plans (more, and the show aborts), each at least this long (show time) before
#: its plan would come too near.
MAKE_WAY_MAX = 2
MAKE_WAY_LEAD_S = 1.0


def flown_on_m(vel_mps, unheard_s: float, limits: Limits) -> float:
    """How far from where it was last heard a drone whose link is lost may hover: it flies on at
    ``vel_mps`` (the show's top speed if unknown) for ``unheard_s`` and PX4's offboard-loss
    timeout (COM_OF_LOSS_T), then brakes into Hold."""
    v = np.asarray(vel_mps, float)
    speed = float(np.linalg.norm(v)) if np.isfinite(v).all() else limits.top_speed_mps
    return speed * (unheard_s + SHOW_PARAMS_FLOAT["COM_OF_LOSS_T"]) + speed**2 / (2 * limits.a_mps2)


class HeldDrones:
    def _take_out(self, k: int, hold: bool) -> None:
        """No more setpoints to this drone; where it is stays an obstacle (``held``, followed while
        it is heard), and a spare is sent for its slot. With ``hold`` PX4's own Hold stops it;
        without, what flies it now (PX4's failsafe, a pilot) goes on."""
        self.held[k] = self._last_seen_m([k])[0]
        if k in self.slot:
            self._left[k] = self.slot.pop(k)
        self.ways.pop(k, None)
        self.aloft.pop(k, None)
        if self.exits.pop(k, None) is not None:  # off its way out too: it hovers, or comes straight down
            self._may_fly_out.discard(k)
        if hold and self.sessions[k].sysid not in self.lost:  # (a lost one was asked at its loss: _silence)
            self._spawn(self.sessions[k].hold())
        self._spawn(self.refill())

    async def _bring_down_held(self, k: int, t: float, abort: bool = True) -> bool:
        """A drone held off its plan comes straight down once nobody's remaining plan comes near
        the column below it while it does (``planner.leaving.plan_held_descent``, off the event
        loop): at once, or after hovering where it is while that stays clear. One falling (a
        motor gone) is past stopping: its column is kept clear of the ways down and in, and the
        show flies on. Otherwise (with ``abort``) the show aborts clear of it. True if it comes
        down."""
        if k in self._landing:
            return True
        if self.leg.kind != "show":  # on a way down (its rows are not the show's): it lands after the others
            return False
        s = self.sessions[k]
        sysid, where, (tau, rate, _) = s.sysid, self.held[k], self.leg.state(t)
        if s.telemetry.vel_ned_mps[2] > FALLING_MPS:
            self._landing.add(k)
            self._event(t, f"drone {sysid}: falling ({s.telemetry.vel_ned_mps[2]:.1f} m/s); its column is kept clear")
            return True
        others = self.flown_slots()
        apart = self.held_apart_m([k])
        until = tau if rate == 0.0 else self.air_end_tau_s  # paused, the others stand where they stopped
        args = (self.leg.trajectory, where, tau, until, others, self.show.limits.top_speed_mps, apart)
        try:
            descent = await self.planning.run(plan_held_descent, *args, LAND_SPEED_MPS, HOLD_STOP_S + LAND_LAG_S)
        except SeparationError as exc:
            descent = None
            why = str(exc)
        if descent is None and await self._fly_out(k):  # (it may not hover there, but may leave)
            return True
        blocked = ""
        if descent is None and abort and rate == 1.0:
            hovers = "held off its plan; hovers where it is until the show's end, and lands after the others"
            blocked = await self._make_way(k, t, where, apart, hovers)
            if not blocked:
                if k in self._may_fly_out:
                    self._spawn(self._fly_out_when_clear(k))
                return True
        if descent is None or (descent.wait_s is not None and descent.wait_s > 0 and rate < 1.0):
            if abort:  # (paused: the show time waits too, so only a way down now would do)
                why = why if descent is None else "paused, and its column is not clear now"
                why += f"; {self._no_way_out.pop(k)}" if k in self._no_way_out else ""
                why += f"; {blocked}" if blocked else ""
                self._event(t, f"drone {sysid}: {why}; the show aborts")
                await self.abort_to_ground()
            return False
        if descent.wait_s is None:
            if await self._fly_out(k):
                return True
            if k not in self._hovering:  # (said once: a blocked way down asks again every second)
                self._hovering.add(k)
                nearer = " of everyone, no nearer than they stand" if descent.clearance_m < apart else ""
                self._event(
                    t,
                    f"drone {sysid}: held off its plan; hovers where it is ({descent.clearance_m:.2f} m clear{nearer}) "
                    "until the show's end, and lands after the others",
                )
                if k in self._may_fly_out:
                    self._spawn(self._fly_out_when_clear(k))
            return True
        self._landing.add(k)
        if descent.wait_s > 0:
            self._event(
                t,
                f"drone {sysid}: held off its plan; hovers where it is until show time {tau + descent.wait_s:.1f} s, "
                f"then straight down ({descent.clearance_m:.2f} m clear)",
            )
            # On show time: a pause holds it with everyone (the same plan, slowed); a way down
            # planned meanwhile keeps its column clear.
            while self.leg.kind == "show" and self.leg.state(self.clock.elapsed())[0] < tau + descent.wait_s:
                await self.clock.sleep(0.1)
            if self.leg.kind != "show":
                return False
        else:
            self._event(
                t, f"drone {sysid}: held off its plan; its column is clear ({descent.clearance_m:.2f} m): straight down"
            )
        await self.clock.sleep(HOLD_STOP_S)
        await s.action.land()
        return True

    async def _make_way(
        self, k: int, t: float, point_m: np.ndarray, apart_m: float, what: str, as_they_stand: bool = True
    ) -> str:
        """Rather than abort the show for drone ``k`` out of control hovering at ``point_m``: the
        few drones whose plans come nearer to it than ``apart_m`` (or, ``as_they_stand``, than
        they are now) leave the show on their certified ways out (``land_one``), each before its
        plan gets there, their slots holes for spares. "" if every one left in time; else why not,
        and the show aborts as before (one that has left stays out)."""
        tau = self.leg.state(t)[0]
        others = np.setdiff1d(self.flown_slots(), [self.slot.get(k, self._left.get(k, -1))])
        args = (self.leg.trajectory, point_m, tau, self.air_end_tau_s, others, self.show.limits.top_speed_mps, apart_m)
        near = await self.planning.run(crowding, *args, as_they_stand)
        flying = {j: q for q, j in self.slot.items() if q not in self.ways and self.sessions[q].sysid not in self.lost}
        if len(near) > MAKE_WAY_MAX:
            return f"{len(near)} drones' plans come too near it (at most {MAKE_WAY_MAX} leave the show for one)"
        if not near or any(j not in flying for j in near):
            return "a plan that comes too near it is not this fleet's to change (another worker's, or off the plan)"
        held = k in self.held
        if held:  # (so the ways out keep the held clearance from where it hovers; a lost one's is kept)
            self._hovering.add(k)
        for j, when in sorted(near.items(), key=lambda item: item[1]):
            q = flying[j]
            left = await self.land_one(self.sessions[q].sysid) and q in self.ways
            if not left or self.ways[q].tau_offset_s > when - MAKE_WAY_LEAD_S:  # (it would get there first)
                if held:
                    self._hovering.discard(k)
                return f"drone {self.sessions[q].sysid} could not leave before its plan comes too near it"
        leaving = ", ".join(str(self.sessions[flying[j]].sysid) for j in sorted(near))
        self._event(
            t,
            f"drone {self.sessions[k].sysid}: {what}; drones {leaving} leave the show to keep {apart_m:.2f} m from it",
        )
        return ""

    async def _landed_by_px4(self, k: int, t: float) -> None:
        """A drone taken out that PX4 lands itself (its critical-battery failsafe, a pilot's switch;
        in ``_landing`` already) comes straight down from where it is, at PX4's landing speed: not
        a drone hovering in the way but a column, kept clear of the ways down and in; the rest of
        the plan must keep clear of it as it descends, or the show aborts clear of it."""
        if self.leg.kind != "show":
            return
        sysid, apart = self.sessions[k].sysid, self.held_apart_m([k])
        clear = await self._px4_descent_clearance_m(k, t)
        if clear >= apart:
            self._event(t, f"drone {sysid}: PX4 lands it; its column is clear ({clear:.2f} m)")
            return
        self._event(
            t,
            f"drone {sysid}: PX4 lands it, and another drone's plan passes {clear:.2f} m from its column "
            f"(to keep {apart:.2f} m); the show aborts clear of it",
        )
        await self.abort_to_ground()

    async def _px4_descent_clearance_m(self, k: int, t: float, after_s: float = 0.0) -> float:
        """How near the rest of the plan comes to held drone ``k``'s column while PX4 lands it,
        ``after_s`` from now (``planner.leaving.descent_clearance_m``, off the event loop): every
        flown slot's plan, and the ways off it (spares coming in, drones flying out)."""
        args = (self.leg.trajectory, self.held[k], self.leg.state(t)[0], self.air_end_tau_s, self.flown_slots())
        speed, ways = self.show.limits.top_speed_mps, self.keepouts(but=k)[0] + self.aloft_elsewhere
        return await self.planning.run(descent_clearance_m, *args, speed, LAND_SPEED_MPS, after_s=after_s, ways=ways)

    async def _battery_failsafe(self, k: int, t: float) -> None:
        """PX4's battery failsafe holds this drone (COM_FAIL_ACT_T), then lands it where it is. If
        nobody's plan comes near that column meanwhile it may; else it flies out of the show on a
        certified way, OFFBOARD again (PX4 takes a mode asked for as the user taking over, and
        lands it no more); with no way out either, PX4 lands it and the show is judged on its
        column (``_landed_by_px4``)."""
        if self.leg.kind != "show" or k in self._landing:
            return
        s = self.sessions[k]
        clear = await self._px4_descent_clearance_m(k, t, after_s=s.failsafe_hold_s + LAND_LAG_S)
        if clear >= self.held_apart_m([k]):
            self._landing.add(k)
            self._event(t, f"drone {s.sysid}: battery failsafe; PX4 lands it, its column clear ({clear:.2f} m)")
            return
        self._may_fly_out.add(k)
        # Planned again while PX4 still holds it, should the show move on while one is planned.
        last = t + s.failsafe_hold_s - LAND_LAG_S  # (its Hold began before its mode reached us)
        while not await self._fly_out(k):
            again = self._no_way_out.get(k) == MOVED_ON and self.clock.elapsed() < last
            if not again or k not in self.held or self.leg.kind != "show":
                break
        if k in self.held:
            self._event(
                t,
                f"drone {s.sysid}: battery failsafe; its column is not clear ({clear:.2f} m) and "
                f"{self._no_way_out.pop(k, 'no way out')}: PX4 lands it",
            )

    def exit_clearance_m(self, k: int) -> float:
        """How far the plans of drones in their bubbles must keep from held drone ``k`` flying out:
        both may be a bubble off their ways, and it as far again as its position is in doubt."""
        radius = self.bubbles.radius_m or bubble_radius_m(self.show.separation.min_distance_m)  # (bubbles off)
        return HARD_CLEARANCE_M + 2 * radius + self.position_uncertainty_m(self.sessions[k])

    def exit_margin_m(self, k: int) -> float:
        """How much further than the separation other ways off the plan keep from its way out."""
        return max(self.exit_clearance_m(k) - self.show.limits.min_separation_m, 0.0)

    async def _fly_out(self, k: int) -> bool:
        """A held drone that followed its plan (taken out for where it may be, not for where it
        went: its RTK lost, say) flies out of the show, dark, on a certified way back and down
        (``planner.leaving.plan_held_exit``), in OFFBOARD again: hovering, it would keep its hole
        from a spare to the show's end. Its bubble is judged on its way, without its doubt
        (that is in the way's clearance); leaving it holds the drone again, for good. False if it
        may not, or no way is clear now (planned from now: deciding it may not hover took a while)."""
        s, t = self.sessions[k], self.clock.elapsed()
        if k not in self.held or k not in self._may_fly_out or self.leg.kind != "show" or k in self._landing:
            return False
        tau, rate, _ = self.leg.state(t)
        if rate != 1.0 or s.link_age_s() > LINK_ALERT_S:
            self._no_way_out[k] = "it may not fly out while the show slows or its link is stale"
            return False
        limits, leg = self.show.limits, self.leg
        ways, columns = self.keepouts(but=k)
        ways += self.aloft_elsewhere
        args = (leg.trajectory, self.held[k], tau, self.flown_slots(), limits.top_speed_mps, self.exit_clearance_m(k))
        try:
            out = await self.planning.run(plan_held_exit, *args, limits, EXIT_LEAD_S, ways, columns)
        except SeparationError as exc:
            self._no_way_out[k] = str(exc)
            return False
        if self.leg is not leg or k not in self.held or leg.state(self.clock.elapsed())[0] > tau + EXIT_LEAD_S / 2:
            self._no_way_out[k] = MOVED_ON
            return False
        self.exits[k] = Leg(out.trajectory, leg.start_s, leg.warp, kind="held_exit", tau_offset_s=out.leave_tau_s)
        del self.held[k]
        self._may_fly_out.discard(k)
        self._hovering.discard(k)
        self.modes.pop(s.sysid, None)  # (from Hold back to OFFBOARD is no "left OFFBOARD")
        self._event(
            t,
            f"drone {s.sysid}: held off its plan; flies out of the show on a certified way (keeping "
            f"{self.exit_clearance_m(k):.2f} m from everyone's plan, or no nearer than they are; closest "
            f"{out.min_distance_m:.2f} m), down after {out.duration_s:.1f} s",
        )
        try:
            await self.clock.sleep(2.0 / self.rate_hz)  # its setpoints first: PX4 refuses OFFBOARD without
            await s.start_offboard()
        except Exception as exc:  # noqa: BLE001 - MAVSDK's OffboardError, our OffboardRefused: it stays in Hold
            if self.exits.pop(k, None) is not None:
                self.held[k] = self._last_seen_m([k])[0]
                self._spawn(s.hold())
                self._event(self.clock.elapsed(), f"drone {s.sysid}: OFFBOARD refused ({exc}); it hovers in Hold")
            return False
        return True

    async def _fly_out_when_clear(self, k: int) -> None:
        """A held drone hovering for want of a clear column tries its way out every EXIT_RETRY_S
        while the show runs: the drones near it move on."""
        while k in self.held and k in self._may_fly_out and self.leg.kind == "show":
            await self.clock.sleep(EXIT_RETRY_S)
            if self.leg.state(self.clock.elapsed())[0] >= self.air_end_tau_s or await self._fly_out(k):
                return

    @property
    def air_end_tau_s(self) -> float:
        """Show time up to which drones taken out must be kept clear of the plan itself."""
        end = self.show.return_tau_s
        return self.leg.trajectory.duration_s if end is None else end

    def _end_clear_of_the_out(self, t: float) -> None:
        """With drones taken out still in the air or landed where they were (held, or silent),
        the show's return to the ground slots is flown as a certified way down clear of them
        (their slots may be under them), from a stop just before it begins."""
        end = self.show.return_tau_s
        if not self.whole_fleet or end is None or self._ending or self.leg.kind != "show":
            return
        if (self.held or self.lost) and self.leg.state(t)[0] >= end - END_LEAD_S:
            self._ending = True
            self._spawn(self._fly_the_end(t))

    async def _fly_the_end(self, t: float) -> None:
        """The show's return clear of every drone taken out here (``_end_clear_of``)."""
        out = [*self.held, *(k for k in self.slot if self.sessions[k].sysid in self.lost)]
        columns = np.array([self.held[k] if k in self.held else self._last_seen_m([k])[0] for k in out])
        rows = np.array(
            sorted(j for k, j in self.slot.items() if self.sessions[k].sysid not in self.lost), dtype=np.intp
        )
        await self._end_clear_of(t, self.show.return_tau_s - END_LEAD_S, columns, rows)

    async def _keep_clear_of_lost(self, k: int, t: float, age_s: float) -> None:
        """A drone whose link is lost flies on to the last setpoint it heard and hovers near it
        (PX4's offboard-loss failsafe after COM_OF_LOSS_T: Hold, the show's COM_OBL_RC_ACT): the
        rest of the plan, to the show's return, must keep clear of there by the held clearance,
        what it flies on in that second and its braking (it is never told to come down), or the
        one or two drones whose plans come nearer leave the show (``_make_way``), or the show
        aborts clear of its column."""
        if self.leg.kind != "show" or k not in self.slot or self.t0 is None:
            return
        heard_s, slot = t - age_s, self.slot[k]
        pos, vel, _ = self.leg.kinematics(heard_s, [slot])
        drift = flown_on_m(vel[0], 0.0, self.show.limits)
        others = np.setdiff1d(self.flown_slots(), [self.slot[k]])
        args = (self.leg.trajectory, pos[0], self.leg.state(t)[0], self.air_end_tau_s, others)
        clear = await self.planning.run(hover_clearance_m, *args, self.show.limits.top_speed_mps)
        apart = self.held_apart_m([k]) + drift
        self._lost_at[k] = (pos[0], apart)  # (a spare's way in, a way out keep that from there too)
        # (where it is is known only to what it may have flown on: no neighbour may stand nearer)
        lost = "link lost, hovering near its last setpoint"
        if clear < apart and (blocked := await self._make_way(k, t, pos[0], apart, lost, as_they_stand=False)):
            self._event(
                t,
                f"drone {self.sessions[k].sysid}: {lost} {clear:.2f} m from another drone's plan (to keep "
                f"{apart:.2f} m); {blocked}; the show aborts",
            )
            await self.abort_to_ground()

    def _flown_on_m(self, k: int) -> float:
        """How far from where it was last seen lost drone ``k`` may hover (``flown_on_m``): it may
        have flown its plan until its setpoints stopped (LINK_ALERT_S unheard), and on at its
        last reported speed."""
        s = self.sessions[k]
        return flown_on_m(s.telemetry.vel_ned_mps, min(s.link_age_s(), LINK_ALERT_S), self.show.limits)

    def flown_slots(self) -> np.ndarray:
        """The slots still flown (or hovered near, a lost drone's), here or by another GCS worker's
        drones: every slot but those this fleet took drones out of and no spare took over. (A
        worker does not know the other workers' holes: their slots count as flown, to be safe.)"""
        out = set(self._left.values()) - set(self.slot.values())
        return np.array([j for j in range(self.show.drones) if j not in out], dtype=np.intp)

    def held_apart_m(self, drones: list[int]) -> float:
        """How far the plans of drones in their bubbles must keep from these held (hovering)
        ones: ``fleet.bubbles.held_clearance_m`` for the least sure of where it is."""
        radius = self.bubbles.radius_m or bubble_radius_m(self.show.separation.min_distance_m)  # (bubbles off)
        worst = max((self.position_uncertainty_m(self.sessions[k]) for k in drones), default=0.0)
        return held_clearance_m(radius, worst)

    def hovering_held(self) -> list[int]:
        """Drones held off their plan that hover in PX4's Hold where they are: heard from, and
        not told to come down."""
        return [k for k in self.held if k not in self._landing and self.sessions[k].link_age_s() <= LINK_ALERT_S]
