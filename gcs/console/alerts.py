"""Alerts newest first, by severity, with the drone; and what commands did."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static

from gcs.console.model import ConsoleModel

STYLE = {"critical": "bold red", "warning": "yellow"}


class AlertsPanel(Static):
    DEFAULT_CSS = """
    AlertsPanel { height: 7; border-top: solid $primary; padding: 0 1; }
    """

    def show(self, model: ConsoleModel, lines: int = 6) -> None:
        text = Text()
        entries = sorted(model.alerts[:50], key=lambda e: (e.acknowledged, e.alert.severity != "critical"))
        for entry in entries[:lines]:
            a = entry.alert
            style = "dim" if entry.acknowledged else STYLE.get(a.severity, "")
            text.append(f"{a.severity:<8} {a}\n", style=style)
        for note in model.notes[: max(0, lines - len(entries[:lines]))]:
            text.append(f"{'note':<8} {note}\n", style="cyan")
        self.update(text if text.plain else Text("no alerts", style="dim"))
