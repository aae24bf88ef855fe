"""What the operator's console knows and decides, apart from any widget: rows, alerts, the clock
line, id selections and the questions dangerous commands ask. Tested without a terminal."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from fleet.alerts import Alert
from fleet.protocol import FenceLayers, Note, PhaseChange, Status
from fleet.show_runner import DroneState

#: Thresholds for flagging a row (the fleet's own alerts use the same figures).
LINK_STALE_S = 1.5
BATTERY_LOW_PCT = 30.0
OFF_PLAN_M = 2.0
#: Alerts kept for the operator (the flight report keeps them all).
MAX_ALERTS = 500
#: The inventory's orders (key ``o`` steps through them); problems come first in each.
SORTS = {
    "id": lambda r: r.sysid,
    "error": lambda r: -r.error_m if r.error_m == r.error_m else 0.0,
    "battery": lambda r: r.battery_pct if r.battery_pct == r.battery_pct else 101.0,
    "link": lambda r: -r.link_age_s if r.link_age_s == r.link_age_s else 0.0,
}


@dataclass(frozen=True)
class Row:
    """One drone as the inventory shows it."""

    sysid: int
    role: str  # "slot 12", "spare", "out"
    mode: str
    armed: bool
    battery_pct: float
    gps_ok: bool
    link_age_s: float
    error_m: float
    led_rgb: tuple[int, int, int]
    pos_show_m: tuple[float, float, float]
    problem: str  # "" when nothing is wrong
    planned_show_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    vel_show_mps: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    kind: str = "show"  # the fleet's role: show, spare, joining, leaving, held, lost, out
    gps_fix: str = ""
    position_uncertainty_m: float = math.nan


def _problem(s: DroneState, flying: bool) -> str:
    if not s.link_age_s <= LINK_STALE_S:  # also NaN: never heard
        return "no link" if math.isinf(s.link_age_s) else f"link {s.link_age_s:.1f} s old"
    if s.battery_pct == s.battery_pct and s.battery_pct < BATTERY_LOW_PCT:
        return f"battery {s.battery_pct:.0f} %"
    if not s.gps_ok:
        return "no GPS"
    if flying and s.slot is not None and s.armed and s.mode != "OFFBOARD":
        return f"left OFFBOARD ({s.mode})"
    if s.tracking_error_m == s.tracking_error_m and s.tracking_error_m > OFF_PLAN_M:
        return f"{s.tracking_error_m:.1f} m off plan"
    return ""


def row_of(s: DroneState, flying: bool) -> Row:
    if s.slot is not None:
        role = f"slot {s.slot + 1}" if s.role == "show" else f"{s.role} {s.slot + 1}"
    else:
        role = s.role if s.role != "show" else ("out" if flying else "spare")
    return Row(
        s.sysid,
        role,
        s.mode,
        s.armed,
        s.battery_pct,
        s.gps_ok,
        s.link_age_s,
        s.tracking_error_m,
        tuple(s.led_rgb),
        tuple(s.pos_show_m),
        _problem(s, flying),
        tuple(s.planned_show_m),
        tuple(s.vel_show_mps),
        s.role,
        s.gps_fix,
        s.position_uncertainty_m,
    )


def parse_ids(text: str) -> set[int] | None:
    """Drone ids from ``"5, 7-9, 100-200"`` (None for an empty text: no filter)."""
    text = text.strip()
    if not text:
        return None
    ids: set[int] = set()
    for part in re.split(r"[,\s]+", text):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise ValueError(f"{part!r} is not an id or a range; write e.g. 5, 7-9, 100-200")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if hi < lo or hi - lo > 100_000:
            raise ValueError(f"{part!r}: a range goes from low to high (e.g. 100-200)")
        ids.update(range(lo, hi + 1))
    return ids


@dataclass
class AlertEntry:
    alert: Alert
    acknowledged: bool = False


@dataclass
class ConsoleModel:
    rows: list[Row] = field(default_factory=list)
    alerts: list[AlertEntry] = field(default_factory=list)  # newest first
    notes: list[str] = field(default_factory=list)  # newest first
    status: Status | None = None
    selection: set[int] | None = None
    attached: bool = False
    layers: FenceLayers | None = None  # the show's geofence layers, read once on attaching
    sort: str = "id"  # a key of SORTS

    @property
    def flying(self) -> bool:
        return self.status is not None and self.status.phase in ("arming", "flying", "landing")

    def update(self, status: Status, states: list[DroneState]) -> None:
        self.status, self.attached = status, True
        self.rows = self._sorted([row_of(s, self.flying) for s in states])

    def _sorted(self, rows: list[Row]) -> list[Row]:
        """Problems first, then the chosen order (the worst first), then by id."""
        by = SORTS[self.sort]
        return sorted(rows, key=lambda r: (r.problem == "", by(r), r.sysid))

    def next_sort(self) -> str:
        names = list(SORTS)
        self.sort = names[(names.index(self.sort) + 1) % len(names)]
        self.rows = self._sorted(self.rows)
        return self.sort

    def add_event(self, event: Alert | PhaseChange | Note) -> None:
        if isinstance(event, Alert):
            if not any(e.alert == event for e in self.alerts):  # a re-attach replays the alerts so far
                self.alerts.insert(0, AlertEntry(event))
                del self.alerts[MAX_ALERTS:]
        elif isinstance(event, Note):
            self.notes.insert(0, event.text)
            del self.notes[MAX_ALERTS:]
        elif self.status is not None:
            self.notes.insert(0, f"{event.phase}{': ' + event.detail if event.detail else ''}")

    def acknowledge_all(self) -> int:
        fresh = [e for e in self.alerts if not e.acknowledged]
        for e in fresh:
            e.acknowledged = True
        return len(fresh)

    def unacknowledged(self) -> int:
        return sum(not e.acknowledged for e in self.alerts)

    def visible_rows(self) -> list[Row]:
        return self.rows if self.selection is None else [r for r in self.rows if r.sysid in self.selection]

    def clock_line(self) -> str:
        s = self.status
        if s is None:
            return "not attached"
        if s.t_s is None:
            return f"{s.show} · {s.drones} drones · {s.phase}"
        sign = "T-" if s.t_s < 0 else "T+"
        progress = min(max(s.t_s / s.duration_s, 0.0), 1.0) if s.duration_s > 0 else 0.0
        bar = "█" * round(8 * progress) + "░" * (8 - round(8 * progress))
        phase = s.phase if s.motion == "show" or s.phase != "flying" else s.motion.upper()
        stage = f" · {s.stage}" if s.stage else ""
        then = f" · next {s.next_stage} in {s.next_in_s:.0f} s" if s.next_stage and s.next_in_s is not None else ""
        unread = f"{self.unacknowledged()} new alerts · " if self.unacknowledged() else ""  # first: it matters most
        return f"{unread}{s.show} · {phase}{stage} · {sign}{abs(s.t_s):.1f}/{s.duration_s:.0f} s {bar}{then}"

    def question(self, command: str, sysid: int | None = None) -> str:
        """What a dangerous command will do, and to whom, for the operator to confirm."""
        n = self.status.drones if self.status else 0
        return {
            "start": f"Connect, preflight, arm all {n} drones and start the show?",
            "abort": f"Abort: all {n} drones stop on the plan, then descend to the ground slots on a certified way?",
            "hold": f"Hold: all {n} drones stop streaming and hover where they are (PX4 Hold)?",
            "land": f"Land drone {sysid}: it leaves the show on a certified way out and lands?",
            "swap": f"Swap drone {sysid}: it leaves the show on a certified way out and a spare takes its slot?",
            "kill": f"KILL drone {sysid}: its motors stop and it falls out of the sky?",
        }[command]
