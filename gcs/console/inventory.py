"""The fleet inventory: one row per drone, problems first."""

from __future__ import annotations

import math

from rich.text import Text
from textual.widgets import DataTable

from fleet.networks import DroneId
from gcs.console.model import Row

COLUMNS = ("id", "net:id", "role", "mode", "armed", "batt %", "GPS", "link s", "err m", "LED", "problem")


def _number(value: float, digits: int) -> str:
    return "–" if value != value or math.isinf(value) else f"{value:.{digits}f}"


#: The GPS column: RTK fixed plainly, anything worse with how far off the drone may be (m).
FIX_SHORT = {"RTK fixed": "RTK", "RTK float": "float", "3D fix": "3D", "2D fix": "2D", "DGPS": "DGPS"}


def _gps(row: Row):
    if not row.gps_ok:
        return Text("no", style="bold red")
    short = FIX_SHORT.get(row.gps_fix, row.gps_fix or "ok")
    if short == "RTK" or not row.position_uncertainty_m < math.inf:
        return short
    return Text(f"{short} {row.position_uncertainty_m:.1f}", style="yellow")


def cells(row: Row) -> tuple:
    """The row's cells; ``net:id`` is the drone's MAVLink network and system id (fleet/networks.py)."""
    r, g, b = row.led_rgb
    wire = DroneId.of(row.sysid)
    return (
        str(row.sysid),
        f"{wire.network}:{wire.sysid}",
        row.role,
        row.mode,
        "yes" if row.armed else "no",
        _number(row.battery_pct, 0),
        _gps(row),
        _number(row.link_age_s, 1),
        _number(row.error_m, 2),
        Text("██", style=f"rgb({r},{g},{b})") if (r, g, b) != (0, 0, 0) else Text("··", style="dim"),
        Text(row.problem, style="bold red") if row.problem else "",
    )


class InventoryTable(DataTable):
    """Drones by row; the cursor stays on the same drone as rows move."""

    DEFAULT_CSS = """
    InventoryTable { height: 1fr; }
    """

    def on_mount(self) -> None:
        self.cursor_type = "row"
        self.zebra_stripes = True
        for name in COLUMNS:
            self.add_column(name, key=name)
        self._keys: list[str] = []
        self._cells: dict[str, tuple] = {}  # what each row shows now

    @property
    def selected_sysid(self) -> int | None:
        if not self._keys or self.cursor_row is None or not 0 <= self.cursor_row < len(self._keys):
            return None
        return int(self._keys[self.cursor_row])

    def show(self, rows: list[Row]) -> None:
        keys = [str(r.sysid) for r in rows]
        shown = {str(r.sysid): cells(r) for r in rows}
        if keys == self._keys:  # same drones in the same order: change only the cells that changed
            for key, new in shown.items():
                for name, value, old in zip(COLUMNS, new, self._cells[key]):
                    if value != old:
                        self.update_cell(key, name, value)
            self._cells = shown
            return
        chosen = self.selected_sysid
        self.clear()
        for key, row_cells in shown.items():
            self.add_row(*row_cells, key=key)
        self._keys, self._cells = keys, shown
        if chosen is not None and str(chosen) in keys:
            self.move_cursor(row=keys.index(str(chosen)))
