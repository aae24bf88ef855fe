"""The fleet service's control protocol, version 1: JSON lines over a Unix domain socket.

Every line is one JSON object, UTF-8, at most ``MAX_LINE_BYTES`` long.

- The service greets each client: ``{"event": "hello", "data": {"protocol": 1, "show": ..., "drones": N, "phase": ...}}``.
- A request: ``{"id": 7, "cmd": "land", "args": {"sysid": 3}}`` (``id`` any JSON number or string,
  echoed back; ``args`` optional).
- Its reply: ``{"id": 7, "ok": true, "result": ...}`` or ``{"id": 7, "ok": false, "error": "one line"}``.
- Events, once subscribed (``subscribe``): ``{"event": "alert" | "phase" | "note", "data": {...}}``.

Commands and their arguments are ``COMMANDS``; a reply's ``result`` for ``snapshot`` is a list of
``DroneState`` objects as dicts, for ``status`` a ``Status``, for ``record`` a ``RecordSoFar``
(its alerts as events' data), for ``fences`` a ``FenceLayers``. Frames: positions in the show frame,
metres; times in show seconds (``t_s``), None before the start.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np

from fleet.alerts import Alert
from planner.geofence import LATENCY_S, PREDICTIVE_MARGIN_M, Geofence

PROTOCOL_VERSION = 1
#: Longest request or event line: a command is tens of bytes; a snapshot of 20,000 drones ~4 MB.
MAX_LINE_BYTES = 64 * 1024
MAX_REPLY_BYTES = 16 * 1024 * 1024

#: Command -> {argument: type}. Phase commands advance a service started with ``--wait``; the
#: others act on the show or ask about it.
COMMANDS: dict[str, dict[str, type]] = {
    "status": {},
    "snapshot": {},
    "record": {},
    "fences": {},
    "subscribe": {},
    "connect": {},
    "preflight": {},
    "start": {},
    "pause": {},
    "resume": {},
    "abort": {},
    "hold": {},
    "land": {"sysid": int},
    "swap": {"sysid": int},
    "keep": {"sysid": int},
    "kill": {"sysid": int, "confirm": bool},
    "light_test": {"sysids": list},
}
#: Arguments that may be left out: a kill without ``confirm`` is refused by the fleet with its
#: reason; a light test without ``sysids`` tests every drone.
OPTIONAL = {"confirm", "sysids"}

#: The phases of a flight, in order; ``failed`` and ``ended`` are terminal.
PHASES = (
    "waiting",
    "connecting",
    "connected",
    "preflight",
    "ready",
    "arming",
    "flying",
    "landing",
    "ended",
    "failed",
)


class ProtocolError(ValueError):
    """A request the service refuses, with a one-line reason for the client (and the request's id
    when it had a valid one, for the reply)."""

    def __init__(self, message: str, rid: object = None) -> None:
        super().__init__(message)
        self.rid = rid


@dataclass(frozen=True)
class PhaseChange:
    phase: str  # one of PHASES
    t_s: float | None  # show time, once the show clock runs
    detail: str = ""


@dataclass(frozen=True)
class Note:
    """A command's outcome as the fleet logged it (pause, resume, abort, land one)."""

    text: str


@dataclass(frozen=True)
class Status:
    phase: str
    show: str
    drones: int
    t_s: float | None
    duration_s: float
    alerts: int
    clients: int
    motion: str = "show"  # what the drones fly: "show", "paused", "abort" (the way down)
    #: The show's own phase now (e.g. "to car", a transition), the next one and the show seconds
    #: until it begins; "" and None before the start, on a way down and after the last.
    stage: str = ""
    next_stage: str = ""
    next_in_s: float | None = None


@dataclass(frozen=True)
class RecordSoFar:
    """The flight record as it stands (the ``record`` query): every alert and command outcome so
    far, the drones out of contact now and the worst tracking error now. The tracks themselves come
    with the flight report at the end."""

    t_s: float | None
    alerts: tuple[Alert, ...]
    events: tuple[str, ...]
    lost: tuple[int, ...]
    flying: int  # drones in the show or joining it
    tracking_error_max_m: float | None

    def as_dict(self) -> dict:
        fields = ("t_s", "events", "lost", "flying", "tracking_error_max_m")
        return {**{k: getattr(self, k) for k in fields}, "alerts": [a.as_dict() for a in self.alerts]}

    @staticmethod
    def of(data: dict) -> RecordSoFar:
        return RecordSoFar(
            data["t_s"],
            tuple(alert_of(a) for a in data["alerts"]),
            tuple(data["events"]),
            tuple(data["lost"]),
            data["flying"],
            data["tracking_error_max_m"],
        )


@dataclass(frozen=True)
class FenceLayers:
    """The show's geofence layers (the ``fences`` query): each drone's bubble around its plan, the
    predictive fence's margin (stopping points: ``latency_s`` then braking at ``decel_mps2``) and
    the hard fence uploaded to every PX4 (None when the show has none). Show frame, metres."""

    bubble_m: float
    predictive_margin_m: float
    decel_mps2: float
    latency_s: float
    fence: Geofence | None

    @staticmethod
    def of_show(show, bubble_m: float) -> FenceLayers:
        return FenceLayers(bubble_m, PREDICTIVE_MARGIN_M, show.limits.a_mps2, LATENCY_S, show.geofence)

    def as_dict(self) -> dict:
        f = self.fence
        fence = None
        if f is not None:
            polygons = [np.asarray(p).tolist() for p in f.polygons]
            fence = {"polygons": polygons, "inclusion": list(f.inclusion), "max_altitude_m": f.max_altitude_m}
            fence["action"] = f.action
        numbers = ("bubble_m", "predictive_margin_m", "decel_mps2", "latency_s")
        return {**{k: getattr(self, k) for k in numbers}, "fence": fence}

    @staticmethod
    def of(data: dict) -> FenceLayers:
        f = data["fence"]
        fence = None
        if f is not None:
            polygons = tuple(np.array(p, dtype=float).reshape(-1, 2) for p in f["polygons"])
            fence = Geofence(polygons, tuple(f["inclusion"]), f["max_altitude_m"], f["action"])
        return FenceLayers(data["bubble_m"], data["predictive_margin_m"], data["decel_mps2"], data["latency_s"], fence)


def parse_request(line: bytes) -> tuple[object, str, dict]:
    """(id, command, arguments) of one request line, or ProtocolError naming what is wrong."""
    try:
        msg = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ProtocolError(f"not a JSON line ({e.__class__.__name__}: {e})") from None
    if not isinstance(msg, dict):
        raise ProtocolError("a request is a JSON object with cmd and optional id and args")
    rid = msg.get("id")
    if rid is not None and (isinstance(rid, bool) or not isinstance(rid, (int, float, str))):
        raise ProtocolError("id must be a number or a string")
    cmd, args = msg.get("cmd"), msg.get("args", {})
    if cmd not in COMMANDS:
        raise ProtocolError(rid=rid, message=f"unknown command {cmd!r}; use one of {', '.join(COMMANDS)}")
    if not isinstance(args, dict):
        raise ProtocolError(rid=rid, message=f"{cmd}: args must be an object")
    spec = COMMANDS[cmd]
    unknown = sorted(set(args) - set(spec))
    if unknown:
        raise ProtocolError(
            rid=rid, message=f"{cmd}: unknown argument {unknown[0]!r}; it takes {', '.join(spec) or 'none'}"
        )
    for name, kind in spec.items():
        if name in OPTIONAL and name not in args:
            continue
        if name not in args:
            raise ProtocolError(rid=rid, message=f"{cmd}: missing argument {name!r} ({kind.__name__})")
        value = args[name]
        if type(value) is not kind:  # no bool for int, no 3.0 for a system id
            raise ProtocolError(rid=rid, message=f"{cmd}: {name} must be {kind.__name__}, got {json.dumps(value)[:40]}")
        if kind is list and not all(type(v) is int for v in value):
            raise ProtocolError(
                rid=rid, message=f"{cmd}: {name} must be a list of system ids, got {json.dumps(value)[:40]}"
            )
    return rid, cmd, args


def finite(value):
    """``value`` with every NaN or infinity as None (JSON has no such numbers): e.g. the tracking
    error of a drone not yet flying."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def encode(obj: dict) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_plain).encode() + b"\n"


def _plain(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON")


def event_of(message: dict) -> Alert | PhaseChange | Note:
    """The typed event of an event line's object."""
    kind, data = message["event"], message["data"]
    if kind == "alert":
        return alert_of(data)
    if kind == "phase":
        return PhaseChange(data["phase"], data["t_s"], data.get("detail", ""))
    if kind == "note":
        return Note(data["text"])
    raise ProtocolError(f"unknown event {kind!r}")


def alert_of(data: dict) -> Alert:
    return Alert(data["kind"], data["detail"], data["t_s"], data["sysid"])


def event_message(event: Alert | PhaseChange | Note) -> dict:
    if isinstance(event, Alert):
        return {"event": "alert", "data": event.as_dict()}
    if isinstance(event, PhaseChange):
        return {"event": "phase", "data": asdict(event)}
    return {"event": "note", "data": asdict(event)}
