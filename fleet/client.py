"""A script's handle on a running fleet service: the same commands, typed, over its control socket.

    async with await FleetClient.open("out/fly/control.sock") as fleet:
        await fleet.connect(); await fleet.preflight(); await fleet.start()   # a service run with --wait
        async for event in fleet.events():
            print(event)

Replies come back in order; events (``Alert``, ``PhaseChange``, ``Note``) queue up from
``subscribe`` on and are read with ``events()``. A refused command raises ``CommandError``.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from pathlib import Path

from fleet.alerts import Alert
from fleet.protocol import (
    MAX_REPLY_BYTES,
    PROTOCOL_VERSION,
    FenceLayers,
    Note,
    PhaseChange,
    RecordSoFar,
    Status,
    encode,
    event_of,
)
from fleet.show_runner import DroneState


class CommandError(RuntimeError):
    """The service refused or failed a command; the message is its one-line reason."""


class FleetClient:
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, hello: dict) -> None:
        self._reader, self._writer, self.hello = reader, writer, hello
        self._next_id = 0
        self._replies: dict[int, asyncio.Future] = {}
        self._events: asyncio.Queue = asyncio.Queue()
        self._pump = asyncio.get_running_loop().create_task(self._read())

    @classmethod
    async def open(cls, path: str | Path, timeout_s: float = 5.0) -> FleetClient:
        reader, writer = await asyncio.wait_for(
            asyncio.open_unix_connection(str(path), limit=MAX_REPLY_BYTES), timeout_s
        )
        hello = json.loads(await asyncio.wait_for(reader.readline(), timeout_s))
        if hello.get("event") != "hello" or hello["data"].get("protocol") != PROTOCOL_VERSION:
            writer.close()
            raise CommandError(f"{path}: not a fleet service speaking protocol {PROTOCOL_VERSION} ({hello!r:.80})")
        return cls(reader, writer, hello["data"])

    async def __aenter__(self) -> FleetClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def close(self) -> None:
        self._pump.cancel()
        self._writer.close()
        try:
            await self._writer.wait_closed()
        except (ConnectionError, OSError):
            pass

    async def _read(self) -> None:
        try:
            while line := await self._reader.readline():
                msg = json.loads(line)
                if "event" in msg:
                    self._events.put_nowait(event_of(msg))
                elif (reply := self._replies.pop(msg.get("id"), None)) is not None and not reply.done():
                    reply.set_result(msg)
        finally:
            for reply in self._replies.values():
                if not reply.done():
                    reply.set_exception(CommandError("the fleet service closed the connection"))
            self._events.put_nowait(None)

    async def request(self, cmd: str, timeout_s: float | None = None, **args):
        """Send one command and return its result (``CommandError`` if refused)."""
        self._next_id += 1
        rid = self._next_id
        reply = self._replies[rid] = asyncio.get_running_loop().create_future()
        self._writer.write(encode({"id": rid, "cmd": cmd, "args": args}))
        await self._writer.drain()
        msg = await asyncio.wait_for(reply, timeout_s)
        if not msg["ok"]:
            raise CommandError(msg["error"])
        return msg["result"]

    async def events(self) -> AsyncIterator[Alert | PhaseChange | Note]:
        """Every event from the subscription on, until the service closes the connection."""
        await self.request("subscribe")
        while (event := await self._events.get()) is not None:
            yield event

    # --- the fleet's commands -----------------------------------------------------------------

    async def status(self) -> Status:
        return Status(**await self.request("status"))

    async def snapshot(self) -> list[DroneState]:
        def number(v):
            return float("nan") if v is None else v

        return [
            DroneState(
                **{
                    **r,
                    "pos_show_m": tuple(number(v) for v in r["pos_show_m"]),
                    "planned_show_m": tuple(number(v) for v in r["planned_show_m"]),
                    "vel_show_mps": tuple(number(v) for v in r["vel_show_mps"]),
                    "led_rgb": tuple(r["led_rgb"]),
                    "battery_pct": number(r["battery_pct"]),
                    "link_age_s": number(r["link_age_s"]),
                    "tracking_error_m": number(r["tracking_error_m"]),
                    "position_uncertainty_m": number(r["position_uncertainty_m"]),
                }
            )
            for r in await self.request("snapshot")
        ]

    async def record(self) -> RecordSoFar:
        """Every alert and command outcome so far, the drones out of contact, the worst tracking."""
        return RecordSoFar.of(await self.request("record"))

    async def fences(self) -> FenceLayers:
        """The show's geofence layers: bubble radius, predictive margin, the hard fence."""
        return FenceLayers.of(await self.request("fences"))

    async def connect(self) -> str:
        return (await self.request("connect"))["phase"]

    async def preflight(self) -> str:
        return (await self.request("preflight"))["phase"]

    async def start(self) -> str:
        return (await self.request("start"))["phase"]

    async def pause(self) -> bool:
        return (await self.request("pause"))["done"]

    async def resume(self) -> bool:
        return (await self.request("resume"))["done"]

    async def abort(self) -> bool:
        """Stop on the plan, then down to the ground on a certified way (``Ctrl-C`` once)."""
        return (await self.request("abort"))["done"]

    async def hold(self) -> bool:
        return (await self.request("hold"))["done"]

    async def land(self, sysid: int) -> bool:
        return (await self.request("land", sysid=sysid))["done"]

    async def swap(self, sysid: int) -> bool:
        """The drone leaves on its way out and a spare takes its slot (False: it cannot leave)."""
        return (await self.request("swap", sysid=sysid))["done"]

    async def kill(self, sysid: int, confirm: bool = False) -> bool:
        return (await self.request("kill", sysid=sysid, confirm=confirm))["done"]

    async def light_test(self, sysids: list[int] | None = None) -> list[str]:
        """Before the start (after preflight): cycle the lights of these drones (every drone without
        ``sysids``); the problems name each drone whose light did not follow."""
        args = {"sysids": list(sysids)} if sysids else {}
        return (await self.request("light_test", timeout_s=60.0, **args))["problems"]
