"""The fleet service: the process that flies a show, commanded through a local control socket.

It runs inside the process that owns the fleet (``dls fly``), on the same event loop as the
setpoint stream, and never waits on a client: replies and events are written without blocking, a
client whose unread output piles up is dropped, and every request is checked (``fleet.protocol``)
before it reaches the fleet. Clients (the console, scripts, the GCS) come and go; the show goes on.
Only the user who started the service (and root) may open the socket: it is created mode 0600.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
from collections.abc import Awaitable, Callable
from dataclasses import asdict
from pathlib import Path

from fleet.alerts import Alert
from fleet.protocol import (
    MAX_LINE_BYTES,
    PROTOCOL_VERSION,
    FenceLayers,
    Note,
    PhaseChange,
    ProtocolError,
    RecordSoFar,
    Status,
    encode,
    event_message,
    finite,
    parse_request,
)
from planner.errors import InputError

log = logging.getLogger(__name__)

#: Unread bytes a client may leave queued before it is dropped (events arrive at ~10 Hz).
MAX_BACKLOG_BYTES = 8 * 1024 * 1024
#: How often the fleet's record is read for new alerts and notes.
WATCH_S = 0.1
#: The phase command a ``wait`` service expects next, by phase.
NEXT_STEP = {"waiting": "connect", "connected": "preflight", "ready": "start"}
#: A Unix socket path longer than this does not fit ``sockaddr_un``.
MAX_SOCKET_PATH = 100

Event = Alert | PhaseChange | Note
#: The reply to a line past the limit (the connection then closes).
TOO_LONG = encode({"id": None, "ok": False, "error": f"line longer than {MAX_LINE_BYTES} bytes"})


class FleetService:
    """Serves ``fleet`` (a ``Fleet`` or ``ShardedFleet``) at ``path``.

    With ``wait`` the flight's phases (connect, preflight, start) each wait for a client's command;
    otherwise the process that flies runs them itself and clients watch and command the show.
    """

    def __init__(self, fleet, show, path: Path | None, wait: bool = False) -> None:
        self.fleet, self.show, self.path, self.wait = fleet, show, path, wait
        self.phase = "waiting"
        self._server: asyncio.AbstractServer | None = None
        self._clients: set[asyncio.StreamWriter] = set()
        self._subscribers: set[asyncio.StreamWriter] = set()
        self._local: list[Callable[[Event], None]] = []
        self._seen_alerts: set[Alert] = set()
        self._notes = 0
        self._watcher: asyncio.Task | None = None
        self._steps: dict[str, asyncio.Future] = {}
        self._handlers: set[asyncio.Task] = set()

    # --- lifetime -----------------------------------------------------------------------------

    async def open(self) -> None:
        if self.path is not None:
            self._server = await asyncio.start_unix_server(
                self._serve, path=self._claim(self.path), limit=MAX_LINE_BYTES
            )
            os.chmod(self.path, 0o600)
        self._watcher = asyncio.get_running_loop().create_task(self._watch())

    @staticmethod
    def _claim(path: Path) -> str:
        """The socket path, checked: fits, and no live service there (a stale file is removed)."""
        text = str(path)
        if len(text.encode()) > MAX_SOCKET_PATH:
            raise InputError(f"control socket {text}: the path is too long for a Unix socket; give a shorter --control")
        if path.exists() or path.is_symlink():
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                probe.connect(text)
            except OSError:
                path.unlink()  # a socket left by a service that ended without cleaning up
            else:
                raise InputError(f"control socket {text}: another fleet service is running there; stop it first")
            finally:
                probe.close()
        path.parent.mkdir(parents=True, exist_ok=True)
        return text

    async def close(self) -> None:
        if self._watcher is not None:
            self._watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._watcher
            self._watcher = None
        self._publish_new()  # the last alerts and notes reach everyone before the end
        for writer in list(self._clients):
            writer.close()
        for task in list(self._handlers):
            task.cancel()
        await asyncio.gather(*self._handlers, return_exceptions=True)
        if self._server is not None:
            self._server.close()
            self._server = None
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
        for step in self._steps.values():
            if not step.done():
                step.cancel()

    # --- the flight's phases ------------------------------------------------------------------

    def set_phase(self, phase: str, detail: str = "") -> None:
        self.phase = phase
        self._publish(PhaseChange(phase, self._show_time(), detail))

    async def step(
        self, name: str, action: Callable[[], Awaitable[object]], doing: str, then: str, detail: Callable[[], str] = str
    ) -> None:
        """Run one phase (``connect``, ``preflight``, ``start``): at once, or with ``wait`` when a
        client asks for it, whose reply then says how it went. Its errors end the flight.
        ``detail()`` describes the outcome (e.g. how many drones answered)."""
        reply = None
        if self.wait:
            reply = await self._steps.setdefault(name, asyncio.get_running_loop().create_future())
        self.set_phase(doing)
        try:
            await action()
        except BaseException as exc:
            if reply is not None and not reply.done():
                reply.set_exception(exc if isinstance(exc, Exception) else RuntimeError("the flight ended"))
            self.set_phase("failed", str(exc))
            raise
        self.set_phase(then, detail())
        if reply is not None and not reply.done():
            reply.set_result(self.phase)

    async def _client_step(self, name: str) -> str:
        expected = NEXT_STEP.get(self.phase)
        if not self.wait:
            raise ProtocolError(f"{name}: this service runs its own phases (start it with --wait to drive them)")
        if expected != name:
            raise ProtocolError(
                f"{name}: not now, the flight is {self.phase}" + (f"; next is {expected}" if expected else "")
            )
        gate = self._steps.setdefault(name, asyncio.get_running_loop().create_future())
        if gate.done():
            raise ProtocolError(f"{name}: already asked for")
        reply = asyncio.get_running_loop().create_future()
        gate.set_result(reply)
        return await reply

    # --- events -------------------------------------------------------------------------------

    def on_event(self, callback: Callable[[Event], None]) -> None:
        """Call ``callback`` with every event in this process (the console renders them)."""
        self._local.append(callback)

    def _show_time(self) -> float | None:
        return None if self.fleet.t0 is None else round(self.fleet.clock.elapsed(), 3)

    def _publish(self, event: Event) -> None:
        for callback in self._local:
            try:
                callback(event)
            except Exception:  # a renderer's bug must not stop the show
                log.exception("event callback failed")
        if self._subscribers:
            line = encode(event_message(event))
            for writer in list(self._subscribers):
                self._send(writer, line)

    def _publish_new(self) -> None:
        record = self.fleet.record
        for alert in list(record.alerts):
            if alert not in self._seen_alerts:
                self._seen_alerts.add(alert)
                self._publish(alert)
        notes = record.events
        for text in notes[self._notes :]:
            self._publish(Note(text))
        self._notes = len(notes)

    async def _watch(self) -> None:
        while True:
            await asyncio.sleep(WATCH_S)
            self._publish_new()

    # --- clients ------------------------------------------------------------------------------

    def _send(self, writer: asyncio.StreamWriter, line: bytes) -> None:
        """Queue a line for a client without waiting; drop the client if it has stopped reading."""
        if writer.is_closing():
            self._forget(writer)
            return
        if writer.transport.get_write_buffer_size() + len(line) > MAX_BACKLOG_BYTES:
            log.warning("dropping a control client that stopped reading")
            writer.close()
            self._forget(writer)
            return
        writer.write(line)

    def _forget(self, writer: asyncio.StreamWriter) -> None:
        self._clients.discard(writer)
        self._subscribers.discard(writer)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._clients.add(writer)
        self._handlers.add(asyncio.current_task())
        hello = {"protocol": PROTOCOL_VERSION, "show": self.show.name, "drones": self.show.drones, "phase": self.phase}
        self._send(writer, encode({"event": "hello", "data": hello}))
        try:
            while not writer.is_closing():
                try:
                    line = await reader.readuntil(b"\n")
                except asyncio.LimitOverrunError:
                    line = None
                except asyncio.IncompleteReadError:
                    break  # the client went away
                if line is None or len(line) > MAX_LINE_BYTES:
                    self._send(writer, TOO_LONG)
                    break  # the rest of that line cannot be told from the next request
                if line.strip():
                    self._send(writer, await self._answer(line, writer))
        except (ConnectionError, OSError):
            pass
        except asyncio.CancelledError:
            pass  # the service is closing; asyncio's server would report a cancelled handler as an error
        finally:
            self._forget(writer)
            self._handlers.discard(asyncio.current_task())
            writer.close()

    async def _answer(self, line: bytes, writer: asyncio.StreamWriter) -> bytes:
        rid = None
        try:
            rid, cmd, args = parse_request(line)
            result = await self._run(cmd, args, writer)
            return encode({"id": rid, "ok": True, "result": result})
        except ProtocolError as exc:
            return encode({"id": rid if exc.rid is None else exc.rid, "ok": False, "error": str(exc)})
        except InputError as exc:
            return encode({"id": rid, "ok": False, "error": str(exc)})
        except Exception as exc:  # the fleet refused or failed: tell the client, keep flying
            log.exception("control command failed")
            return encode({"id": rid, "ok": False, "error": f"{exc.__class__.__name__}: {exc}"})

    async def _run(self, cmd: str, args: dict, writer: asyncio.StreamWriter):
        fleet = self.fleet
        if cmd == "status":
            return asdict(self.status())
        if cmd == "snapshot":
            return [finite(asdict(s)) for s in fleet.snapshot()]
        if cmd == "record":
            return finite(self.record().as_dict())
        if cmd == "fences":
            return FenceLayers.of_show(self.show, self.fleet.bubble_radius_m).as_dict()
        if cmd == "subscribe":
            self._publish_new()  # to those already subscribed: the replay below has them all once
            self._subscribers.add(writer)
            for alert in fleet.record.alerts:  # what a console attaching mid-show has missed
                self._send(writer, encode(event_message(alert)))
            return {"alerts_so_far": len(fleet.record.alerts)}
        if cmd in ("connect", "preflight", "start"):
            return {"phase": await self._client_step(cmd)}
        if self.phase != "flying" and cmd in ("pause", "resume", "abort"):
            raise ProtocolError(f"{cmd}: only while flying (the flight is {self.phase})")
        if cmd == "pause":
            return {"done": await fleet.pause()}
        if cmd == "resume":
            return {"done": await fleet.resume()}
        if cmd == "abort":
            return {"done": await fleet.abort_to_ground()}
        if cmd == "hold":
            await fleet.hold_all()
            return {"done": True}
        if cmd == "land":
            return {"done": (await fleet.land_one(args["sysid"])) is not False}
        if cmd == "swap":
            return {"done": await fleet.swap(args["sysid"])}
        if cmd == "keep":
            return {"done": await fleet.keep_hole(args["sysid"])}
        if cmd == "light_test":
            if self.phase not in ("ready",):
                raise ProtocolError(f"light_test: after preflight, before the start (the flight is {self.phase})")
            return {"problems": await fleet.light_test(args.get("sysids") or None)}
        if cmd == "kill":
            await fleet.kill_one(args["sysid"], confirm=args.get("confirm", False))
            return {"done": True}
        raise ProtocolError(f"unknown command {cmd!r}")  # COMMANDS and this method disagree

    def status(self) -> Status:
        return Status(
            self.phase,
            self.show.name,
            self.show.drones,
            self._show_time(),
            float(self.show.duration_s),
            len(self.fleet.record.alerts),
            len(self._clients),
            self._motion(),
            *self._stages(),
        )

    def _stages(self) -> tuple[str, str, float | None]:
        """The show's phase at the show time the drones fly now, and what comes next."""
        leg = self.fleet.leg
        if self.fleet.t0 is None or leg.kind != "show":
            return "", "", None
        tau = leg.state(self.fleet.clock.elapsed())[0]
        phases = self.show.phases
        for k, p in enumerate(phases):
            if tau < p.end_s:
                if tau < p.start_s:  # before T
                    return "", p.name, round(p.start_s - tau, 1)
                after = phases[k + 1] if k + 1 < len(phases) else None
                return p.name, after.name if after else "", round(p.end_s - tau, 1) if after else None
        return "", "", None

    def record(self) -> RecordSoFar:
        """The flight so far, from the fleet's record and its snapshot (a sharded fleet's tracks are
        in its workers until the end; their alerts and states are here)."""
        states = self.fleet.snapshot()
        flying = [s for s in states if s.role in ("show", "joining")]
        errors = [s.tracking_error_m for s in flying if s.tracking_error_m == s.tracking_error_m]
        return RecordSoFar(
            self._show_time(),
            tuple(self.fleet.record.alerts),
            tuple(self.fleet.record.events),
            tuple(s.sysid for s in states if s.role == "lost"),
            len(flying),
            max(errors, default=None),
        )

    def _motion(self) -> str:
        leg = self.fleet.leg
        return "paused" if leg.kind == "show" and leg.warp.paused else leg.kind
