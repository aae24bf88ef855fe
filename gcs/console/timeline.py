"""The show's line: phase, the show clock (T-, T+), progress, unread alerts."""

from __future__ import annotations

from textual.widgets import Static


class Timeline(Static):
    DEFAULT_CSS = """
    Timeline { height: 1; background: $boost; color: $text; padding: 0 1; }
    """
