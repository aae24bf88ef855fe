"""Alerts: what went wrong in flight, as values. A console, the flight report or a TUI renders
them; tests and scripts read their kind and fields, never parse their text."""

from __future__ import annotations

from dataclasses import dataclass

LINK_ALERT_S = 1.5  # telemetry older than this raises a link-loss alert

#: Each kind of alert and how bad it is: critical needs the operator now, warning soon.
SEVERITY = {
    "link_lost": "critical",
    "link_back": "warning",
    "off_plan": "critical",
    "battery_low": "warning",
    "left_offboard": "critical",
    "silent_at_end": "warning",
    "armed_at_end": "critical",
    "bubble_left": "critical",
    "fence_predicted": "critical",
    "task_failed": "critical",
    "spare_sent": "warning",
    "spare_joined": "warning",
    "hole_open": "critical",
    "abort_blocked": "critical",
    "abort_asked": "critical",  # by a GCS worker's safety layer, of its coordinator
    "worker_lost": "critical",
    "stream_stalled": "warning",
}


@dataclass(frozen=True)
class Alert:
    kind: str  # a key of SEVERITY
    detail: str  # what happened, as the end of a sentence about the drone
    t_s: float | None = None  # show time, when it happened in the show
    sysid: int | None = None  # the drone, when it is about one

    def __post_init__(self) -> None:
        if self.kind not in SEVERITY:
            raise ValueError(f"unknown alert kind {self.kind!r}")

    @property
    def severity(self) -> str:
        return SEVERITY[self.kind]

    def __str__(self) -> str:
        when = f"t={self.t_s:.1f} s " if self.t_s is not None else ""
        who = f"drone {self.sysid}: " if self.sysid is not None else ""
        return f"{when}{who}{self.detail}"

    def as_dict(self) -> dict:
        """Its fields, its severity and its sentence (JSON: the report, the control socket)."""
        return {
            "kind": self.kind,
            "severity": self.severity,
            "t_s": self.t_s,
            "sysid": self.sysid,
            "detail": self.detail,
            "text": str(self),
        }
