"""What a fleet answers to: one set of commands for a fleet in this process (``Fleet``) and one
sharded over GCS worker processes (``ShardedFleet``), so that the service, ``dls fly`` and scripts
drive either alike. The flight as a whole (``fly``), the checks every fleet makes before a
dangerous command and what it tells the operator of holes live here once; each fleet implements
the steps.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod

import numpy as np

from fleet.alerts import Alert
from planner.descent import column_clearance
from planner.errors import InputError
from planner.insertion import spares_in_order

#: Spares tried for a hole in one refill after its chosen one is refused (each way in is a
#: planning of its own; holes are tried again every second).
FALLBACK_SPARES = 2
#: Faults a test injects through PX4's own failure injection (MAV_CMD_INJECT_FAILURE, allowed by
#: SYS_FAILURE_EN): MAVSDK's failure unit, type and instance (motor 1 of the quad; PX4 SITL takes these).
FAULTS = {
    "motor": ("SYSTEM_MOTOR", "OFF", 1),
    "battery": ("SYSTEM_BATTERY", "OFF", 0),
    "link": ("SYSTEM_MAVLINK_SIGNAL", "OFF", 0),
    "gps": ("SENSOR_GPS", "WRONG", 0),  # a wrong position: our simulator's RTK lost, wandering
}


class FleetCommands(ABC):
    """The commands of a fleet (the control protocol's, ``fleet.protocol.COMMANDS``). Times are
    on ``self.clock`` (a ``fleet.clock.ShowClock``); ``self.record`` is the flight so far."""

    async def fly(self):
        """Preflight, start, the show, and the landing whatever happens: the flight record."""
        await self.preflight()
        await self.start()
        try:
            await self.stream()
        finally:
            await self.finish()
        return self.record

    async def kill_one(self, sysid: int, confirm: bool = False) -> None:
        """Cut one drone's motors (it falls): only with ``confirm``, and it leaves the show."""
        if not confirm:
            raise InputError(f"kill drone {sysid} needs confirmation: it falls out of the sky")
        await self._kill(sysid)

    async def inject_failure(self, sysid: int, fault: str) -> None:
        """A test's fault on one drone (``FAULTS``), through PX4's failure injection: what the
        geofence layers and the spares are tested against, on the simulator or PX4 SITL."""
        if fault not in FAULTS:
            raise InputError(f"no fault {fault!r}: give one of {', '.join(FAULTS)}")
        await self._inject(sysid, fault)

    def _event(self, t: float, text: str) -> None:
        self.record.events.append(f"t={t:.1f} s {text}")

    def _wants_spare(self, slot: int) -> bool:
        """A hole a spare should take: asked for by the operator (swap), or any not vetoed
        (keep) while the fleet swaps on its own."""
        return slot in self._wanted or (self.auto_swap and slot not in self._vetoed)

    async def _end_clear_of(self, t: float, from_tau_s: float, columns_m: np.ndarray, rows: np.ndarray) -> None:
        """The show's own return from ``from_tau_s`` if the slots ``rows`` keep the separation
        from the columns of every drone taken out (hovering, landed or silent: each may come down
        where it is, or stands there), else a certified way down clear of them."""
        args = (self.leg.trajectory, columns_m, self.show.limits, True, from_tau_s, rows)
        clear = await self.planning.run(column_clearance, *args)
        if clear >= self.show.limits.min_separation_m:
            self._event(
                t,
                f"end: the show's return passes {clear:.2f} m from the {len(columns_m)} drones taken out; flown as planned",
            )
            return
        self._event(t, f"end: the show's return passes {clear:.2f} m from a drone taken out; a way down clear of them")
        await self.abort_to_ground("end")

    def _assign_spares(self, holes: list[int], spots_m: np.ndarray, tau_s: float, t: float) -> dict[int, list[int]]:
        """Which spares (rows of ``spots_m``) to try for each hole, in turn, the holes in the order
        to try them: the optimal choice on time to get there at show time ``tau_s``, then the
        nearest of those nobody's choice took (``planner.insertion.spares_in_order``). Holes
        refused before (their drone hovering in them, say) choose after the others, from the
        spares left: the nearest spare is not spent on a hole it cannot reach while another
        could take it. A hole left without one is told so."""
        limits, fresh = self.show.limits, [j for j in holes if j not in self._told]
        order = spares_in_order(self.leg.trajectory, fresh, spots_m, tau_s, limits, FALLBACK_SPARES)
        left = np.array([r for r in range(len(spots_m)) if r not in {rows[0] for rows in order.values()}], dtype=int)
        refused = [j for j in holes if j in self._told]
        if refused and len(left):
            later = spares_in_order(self.leg.trajectory, refused, spots_m[left], tau_s, limits, FALLBACK_SPARES)
            order.update({j: left[rows].tolist() for j, rows in sorted(later.items())})
        for j in holes:
            if j not in order:
                self._tell_hole(t, j, "no spare left")
        return order

    @staticmethod
    async def _send_in_turn(order: dict[int, list[int]], send) -> int:
        """Each hole's spares (``_assign_spares``, holes in its order) tried in turn with
        ``send(row, slot)`` until one goes, a spare sent at most once. Returns how many went."""
        sent: set[int] = set()
        for j, rows in order.items():
            for r in (r for r in rows if r not in sent):
                if await send(r, j):
                    sent.add(r)
                    break
        return len(sent)

    def _tell_hole(self, t: float, slot: int, why: str) -> None:
        """A hole that stays, told once for each reason until a spare is sent to it
        (``self._told``): a refill tried again each second is told again only when why it
        fails changes (a column still over the slot, then no time left, say), not its figures."""
        reason = re.sub(r"\d+(\.\d+)?", "#", why)
        if self._told.get(slot) != reason:
            self._told[slot] = reason
            self._raise(Alert("hole_open", f"slot {slot + 1} stays empty: {why}", t))

    @abstractmethod
    def _raise(self, alert: Alert) -> None:
        """Add an alert to the flight's record."""

    @abstractmethod
    async def connect(self, timeout_s: float = 20.0) -> None: ...

    @abstractmethod
    async def preflight(self) -> None:
        """Every drone ready and on its slot, or PreflightError naming each one that is not."""

    @abstractmethod
    async def start(self) -> None:
        """Arm, spool up, check the stream's rate, then T for everyone."""

    @abstractmethod
    async def stream(self) -> None:
        """Until the show (or the way down that replaced it) has ended."""

    @abstractmethod
    async def finish(self, timeout_s: float = 60.0):
        """Land everyone, wait until all are disarmed: the flight record."""

    @abstractmethod
    def snapshot(self) -> list:
        """Every drone's state now (``DroneState``), in show-number order."""

    @abstractmethod
    async def pause(self) -> bool: ...

    @abstractmethod
    async def resume(self) -> bool: ...

    @abstractmethod
    async def abort_to_ground(self) -> bool:
        """Every drone down to its ground slot on a certified way."""

    @abstractmethod
    async def hold_all(self) -> None: ...

    @abstractmethod
    async def land_one(self, sysid: int): ...

    @abstractmethod
    async def swap(self, sysid: int) -> bool:
        """``sysid`` leaves the show and a spare takes its slot."""

    @abstractmethod
    async def light_test(self, sysids: list[int] | None = None) -> list[str]: ...

    @abstractmethod
    async def _kill(self, sysid: int) -> None: ...

    @abstractmethod
    async def close(self) -> None: ...
