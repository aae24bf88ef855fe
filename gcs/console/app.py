"""``dls gcs``: the operator's console, a client of a running fleet service.

The console never hosts the setpoint stream: it attaches to the service's control socket, reads
the snapshot twice a second and the events as they come, and sends commands. Closing it (or its
crash) leaves the show flying; started again it attaches again. A lost connection is retried.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterable
from contextlib import suppress
from pathlib import Path

from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.css.query import NoMatches
from textual.screen import Screen
from textual.widgets import Footer, Input, TabbedContent, TabPane

from fleet.alerts import Alert
from fleet.client import CommandError, FleetClient
from gcs.console.alerts import AlertsPanel
from gcs.console.confirm import ConfirmScreen
from gcs.console.fences import FencePanel
from gcs.console.inventory import InventoryTable
from gcs.console.map import MapView
from gcs.console.model import ConsoleModel, parse_ids
from gcs.console.timeline import Timeline

#: Snapshot reads a second: the inventory's refresh rate.
REFRESH_HZ = 2.0


class ConsoleApp(App):
    """The show's line; the fleet inventory, the map or the geofence layers; alerts and notes;
    the commands from keys and the command palette (ctrl+p)."""

    TITLE = "dls"
    CSS = """
    #filter { display: none; height: 3; }
    #filter.shown { display: block; }
    #tabs { height: 1fr; }
    #tabs TabPane { height: 1fr; padding: 0; }
    """
    BINDINGS = [
        Binding("s", "start", "start"),
        Binding("p", "pause", "pause"),
        Binding("r", "resume", "resume"),
        Binding("a", "abort", "abort"),
        Binding("l", "land", "land"),
        Binding("w", "swap", "swap"),
        Binding("v", "keep", "keep slot empty", show=False),
        Binding("h", "hold", "hold"),
        Binding("t", "light_test", "lights"),
        Binding("k", "kill", "kill"),
        Binding("slash", "filter", "ids"),
        Binding("x", "acknowledge", "ack"),
        Binding("o", "sort", "order"),
        Binding("1", "tab('inventory')", "drones", show=False),
        Binding("2", "tab('map')", "map", show=False),
        Binding("3", "tab('fences')", "fences", show=False),
        Binding("q", "quit", "quit (the show goes on)"),
    ]
    #: The command palette's entries: (title, what it does, action).
    PALETTE = (
        ("Start the show", "connect, preflight, arm and start (asks first)", "start"),
        ("Pause", "every drone stops on its certified path", "pause"),
        ("Resume", "the show goes on from where it paused", "resume"),
        ("Abort to the ground", "stop on the plan, then down on a certified way (asks first)", "abort"),
        ("Hold all", "every drone hovers where it is in PX4 Hold (asks first)", "hold"),
        ("Land the selected drone", "it leaves on a certified way out (asks first)", "land"),
        ("Swap the selected drone for a spare", "it leaves, a spare takes its slot (asks first)", "swap"),
        ("Keep the selected drone's slot empty", "no spare takes it; one not yet off the ground stays", "keep"),
        ("Kill the selected drone", "its motors stop: it falls (asks first)", "kill"),
        ("Light test", "cycle the selected drones' lights before the start", "light_test"),
        ("Select drones by id", "e.g. 5, 7-9, 100-200", "filter"),
        ("Acknowledge alerts", "mark every alert seen", "acknowledge"),
        ("Order the drones", "by id, tracking error, battery or link age; problems first", "sort"),
        ("Show the drones", "the fleet inventory", "tab('inventory')"),
        ("Show the map", "top and audience views of planned and flown positions", "tab('map')"),
        ("Show the geofence layers", "bubble, predictive and hard fence, nearest drones", "tab('fences')"),
    )

    def __init__(self, socket_path: Path | str) -> None:
        super().__init__()
        self.socket_path = Path(socket_path)
        self.model = ConsoleModel()
        self.client: FleetClient | None = None

    def compose(self) -> ComposeResult:
        yield Timeline("attaching…", id="timeline")
        yield Input(placeholder="drone ids, e.g. 5, 7-9, 100-200 (empty: all)", id="filter")
        with TabbedContent(initial="inventory-tab", id="tabs"):
            with TabPane("Drones [1]", id="inventory-tab"):
                yield InventoryTable(id="inventory")
            with TabPane("Map [2]", id="map-tab"):
                yield MapView(self.model, id="map")
            with TabPane("Fences [3]", id="fences-tab"):
                yield FencePanel(id="fences")
        yield AlertsPanel(id="alerts")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one(InventoryTable).focus()
        self.run_worker(self._attach(), exclusive=True, group="attach")

    # --- the link to the service ----------------------------------------------------------------

    async def _attach(self) -> None:
        """Attach, then refresh until the service goes; then try again every second."""
        while True:
            try:
                self.client = await FleetClient.open(self.socket_path, timeout_s=2.0)
            except (TimeoutError, OSError, CommandError, ValueError):
                self.model.attached = False
                self._say(f"no fleet service at {self.socket_path}; retrying")
                await asyncio.sleep(1.0)
                continue
            try:
                self.model.layers = await self.client.fences()
            except CommandError:
                self.model.layers = None  # a service older than the fences query
            self._alerted = asyncio.Event()
            events = asyncio.create_task(self._events(self.client))
            try:
                while not events.done():
                    await self.refresh_now()
                    try:  # an alert brings the next refresh forward: its drone's row shows at once
                        await asyncio.wait_for(self._alerted.wait(), 1.0 / REFRESH_HZ)
                    except TimeoutError:
                        pass
                    self._alerted.clear()
            except (CommandError, OSError, ConnectionError):
                pass
            finally:
                events.cancel()
                await self.client.close()
                self.client = None
                self.model.attached = False
                self._say("the fleet service closed the connection; re-attaching")
            await asyncio.sleep(1.0)

    async def _events(self, client: FleetClient) -> None:
        async for event in client.events():
            self.model.add_event(event)
            with suppress(NoMatches):  # (closing: see _say)
                self.query_one(AlertsPanel).show(self.model)
            if isinstance(event, Alert):
                self._alerted.set()

    async def refresh_now(self) -> None:
        client = self.client
        if client is None:
            return
        status, states = await client.status(), await client.snapshot()
        self.model.update(status, states)
        with suppress(NoMatches):  # (closing: see _say)
            self.query_one(Timeline).update(self.model.clock_line())
            self.show_model()

    def _say(self, text: str) -> None:
        """The timeline's line, from the attach worker, which can outlive the widgets for a moment
        while the console closes (a refresh then found no Timeline and failed the app's exit)."""
        with suppress(NoMatches):
            self.query_one(Timeline).update(text)

    def show_model(self) -> None:
        """The view shown and the alerts, from the model (a view is brought up to date when it is
        chosen: a thousand rows cost a refresh's time)."""
        view = self.query_one(TabbedContent).active
        if view == "inventory-tab":
            self.query_one(InventoryTable).show(self.model.visible_rows())
        elif view == "map-tab":
            self.query_one(MapView).refresh()
        else:
            self.query_one(FencePanel).show(self.model)
        self.query_one(AlertsPanel).show(self.model)

    # --- commands -------------------------------------------------------------------------------

    async def _send(self, label: str, *steps: tuple[str, dict]) -> None:
        """Send commands in order; the first refusal stops and says why."""
        if self.client is None:
            self.notify(f"{label}: not attached to a fleet service", severity="error")
            return
        try:
            for cmd, args in steps:
                await self.client.request(cmd, **args)
        except CommandError as exc:
            self.notify(f"{label} refused: {exc}", severity="error", timeout=8)
            return
        self.notify(f"{label}: done")
        await self.refresh_now()

    def _confirmed(self, question: str, label: str, *steps: tuple[str, dict]) -> None:
        def answered(yes: bool | None) -> None:
            if yes:
                self.run_worker(self._send(label, *steps), group="command")
            else:
                self.notify(f"{label}: cancelled")

        self.push_screen(ConfirmScreen(question), answered)

    def _selected(self, label: str) -> int | None:
        sysid = self.query_one(InventoryTable).selected_sysid
        if sysid is None:
            self.notify(f"{label}: select a drone first (arrow keys)", severity="warning")
        return sysid

    def action_start(self) -> None:
        self._confirmed(self.model.question("start"), "start", ("connect", {}), ("preflight", {}), ("start", {}))

    def action_pause(self) -> None:
        self.run_worker(self._send("pause", ("pause", {})), group="command")

    def action_resume(self) -> None:
        self.run_worker(self._send("resume", ("resume", {})), group="command")

    def action_abort(self) -> None:
        self._confirmed(self.model.question("abort"), "abort", ("abort", {}))

    def action_hold(self) -> None:
        self._confirmed(self.model.question("hold"), "hold", ("hold", {}))

    def action_land(self) -> None:
        if (sysid := self._selected("land")) is not None:
            self._confirmed(self.model.question("land", sysid), f"land {sysid}", ("land", {"sysid": sysid}))

    def action_swap(self) -> None:
        if (sysid := self._selected("swap")) is not None:
            self._confirmed(self.model.question("swap", sysid), f"swap {sysid}", ("swap", {"sysid": sysid}))

    def action_keep(self) -> None:
        if (sysid := self._selected("keep")) is not None:
            self.run_worker(self._send(f"keep {sysid}", ("keep", {"sysid": sysid})), group="command")

    def action_kill(self) -> None:
        if (sysid := self._selected("kill")) is not None:
            self._confirmed(
                self.model.question("kill", sysid), f"kill {sysid}", ("kill", {"sysid": sysid, "confirm": True})
            )

    def action_light_test(self) -> None:
        """Before the start: preflight if not yet done, then cycle the lights of the drones the id
        filter selects (every drone without one)."""
        self.run_worker(self._light_test(), group="command")

    async def _light_test(self) -> None:
        if self.client is None:
            self.notify("light test: not attached to a fleet service", severity="error")
            return
        phase = self.model.status.phase if self.model.status else ""
        try:
            for cmd in {"waiting": ("connect", "preflight"), "connected": ("preflight",)}.get(phase, ()):
                await self.client.request(cmd)
            problems = await self.client.light_test(sorted(self.model.selection or ()))
        except CommandError as exc:
            self.notify(f"light test refused: {exc}", severity="error", timeout=8)
            return
        if problems:
            self.notify("; ".join(problems), title="light test", severity="warning", timeout=15)
        else:
            self.notify("light test: every light checked followed")
        await self.refresh_now()

    def action_tab(self, name: str) -> None:
        self.query_one(TabbedContent).active = f"{name}-tab"
        self.query_one({"inventory": InventoryTable, "map": MapView, "fences": FencePanel}[name]).focus()
        self.show_model()

    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        for title, what, action in self.PALETTE:
            yield SystemCommand(title, what, lambda action=action: self.run_action(action))

    def action_sort(self) -> None:
        self.notify(f"drones by {self.model.next_sort()} (problems first)")
        self.action_tab("inventory")

    def action_acknowledge(self) -> None:
        self.notify(f"{self.model.acknowledge_all()} alerts acknowledged")
        self.query_one(AlertsPanel).show(self.model)

    def action_filter(self) -> None:
        box = self.query_one("#filter", Input)
        box.add_class("shown")
        box.focus()

    def on_input_submitted(self, message: Input.Submitted) -> None:
        try:
            self.model.selection = parse_ids(message.value)
        except ValueError as exc:
            self.notify(str(exc), severity="error")
            return
        message.input.remove_class("shown")
        self.action_tab("inventory")


def run_console(socket_path: Path) -> int:
    ConsoleApp(socket_path).run()
    return 0
