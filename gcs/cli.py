"""The ``dls`` command line: formations, show specs, the demo.

Bad input ends with one line on stderr and exit code 2; nothing is written in that case.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from planner.budget import MAX_COORD_M, MAX_DRONES, MAX_EXPORT_RATE_HZ, MAX_EXPORT_ROWS, MAX_SIZE_M, MIN_SEPARATION_M
from planner.choices import FILL_CHOICES, KINDS, PIXEL_SELECTIONS, PLANES
from planner.errors import InputError, SeparationError

if TYPE_CHECKING:
    import numpy as np

# Each command imports what it needs when it runs: numpy, matplotlib, numba, trimesh and MAVSDK
# cost seconds together, and `dls --help` or a text-only show should not wait for all of them.

#: MAVLink system ids of one simulated fleet (1-255).
EXIT_UNSAFE = 1
EXIT_BAD_INPUT = 2


class Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (usage is one ``--help`` away)."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def number(
    lo: float | None = None, hi: float | None = None, *, above: float | None = None, whole: bool = False, unit: str = ""
):
    """An argparse type: a finite number (``whole``: an integer) within [lo, hi] (or above ``above``)."""

    def parse(text: str):
        try:
            value = int(text) if whole else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {'whole ' if whole else ''}number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number")
        suffix = f" {unit}" if unit else ""
        shown = (lambda v: f"{v:d}") if whole else (lambda v: f"{v:g}")
        if above is not None and value <= above:
            raise argparse.ArgumentTypeError(f"{text} must be above {above:g}{suffix}")
        if lo is not None and value < lo:
            raise argparse.ArgumentTypeError(f"{text} is below {shown(lo)}{suffix}; give {shown(lo)} or more")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"{text} is above {shown(hi)}{suffix}; give {shown(hi)} or less")
        return value

    parse.__name__ = "whole number" if whole else "number"
    return parse


def _triple(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not x,y,z in metres (e.g. 0,0,20)") from None
    if not all(math.isfinite(v) and abs(v) <= MAX_COORD_M for v in (x, y, z)):
        raise argparse.ArgumentTypeError(f"{text!r}: give finite x,y,z within ±{MAX_COORD_M:g} m (e.g. 0,0,20)")
    return x, y, z


def _color(text: str) -> tuple[int, int, int]:
    from planner.colors import parse_rgb

    rgb = parse_rgb(text)
    if rgb is None:
        raise argparse.ArgumentTypeError(f"{text!r} is not a colour; give #rrggbb or a name like red")
    return rgb


def write_points_csv(target: Path, points_m: np.ndarray, colors_rgb: np.ndarray, inputs=()) -> None:
    import csv

    from gcs.files import atomic_path

    with atomic_path(target, "-o", inputs) as tmp, open(tmp, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["x", "y", "z", "r", "g", "b"])
        for p, c in zip(points_m, colors_rgb):
            out.writerow([f"{p[0]:.4f}", f"{p[1]:.4f}", f"{p[2]:.4f}", int(c[0]), int(c[1]), int(c[2])])


#: Spec keys as the formation command's flags, for messages the planner words for spec files.
FLAG_OF_KEY = {
    "size_m": "--size",
    "count": "--count",
    "drones": "--count",
    "spacing_m": "--spacing",
    "min_spacing_m": "--min-spacing",
    "center_m": "--center",
    "fill": "--fill",
    "pixels": "--pixels",
    "threshold": "--threshold",
}


def in_flags(message: str) -> str:
    """``use size_m = 27.7`` as the command line says it: ``use --size 27.7``."""
    return re.sub(rf"\b({'|'.join(FLAG_OF_KEY)}) = ", lambda m: FLAG_OF_KEY[m.group(1)] + " ", message)


def cmd_formation(args: argparse.Namespace) -> int:
    try:
        return _formation(args)
    except InputError as exc:
        raise type(exc)(in_flags(str(exc))) from None


def _formation(args: argparse.Namespace) -> int:
    from gcs.files import check_distinct, check_output
    from planner.formation import FormationSpec, make_formation
    from planner.placement import Placement

    source = Path(args.source) if args.kind in ("picture", "svg", "points", "mesh") else None
    check_distinct({"-o": args.output, "--preview": args.preview})
    check_output(args.output, "-o", [source])
    if args.preview:
        check_output(args.preview, "--preview", [source])

    spec = FormationSpec(
        kind=args.kind,
        source=args.source,
        name=args.name or "",
        count=args.count,
        spacing_m=args.spacing,
        placement=Placement(
            args.size if args.size or args.kind == "points" else 10.0,
            args.center,
            args.plane,
            args.yaw,
            args.pitch,
            args.roll,
        ),
        fill=args.fill,
        font=args.font,
        pixels=args.pixels,
        threshold=args.threshold,
        color_rgb=args.color,
        min_spacing_m=args.min_spacing,
        seed=args.seed,
    )
    t0 = time.perf_counter()
    formation = make_formation(spec)
    elapsed = time.perf_counter() - t0
    if args.preview:
        from gcs.preview import render_formations

        render_formations([formation], args.preview)
    write_points_csv(args.output, formation.points_m, formation.colors_rgb, [source])
    lo, hi = formation.points_m.min(axis=0), formation.points_m.max(axis=0)
    print(
        f"{formation.name}: {len(formation)} drones, min spacing {formation.min_spacing_m:.2f} m, "
        f"extent {hi[0] - lo[0]:.1f} x {hi[1] - lo[1]:.1f} x {hi[2] - lo[2]:.1f} m, made in {elapsed:.2f} s -> {args.output}"
    )
    for note in formation.notes:
        print(f"warning: {note}")
    return 0


def show_bytes(show, target: Path) -> bytes:
    """The show file's bytes, loaded back first as a later command would: what we write, we accept."""
    from planner import showfile

    data = showfile.dumps(show)
    showfile.loads(data, str(target), show.separation)
    return data


def cmd_plan(args: argparse.Namespace) -> int:
    from gcs.files import atomic_path, check_output
    from planner.profiling import Stopwatch
    from planner.show import plan_show
    from planner.spec import load_spec

    check_output(args.output, "-o", [args.spec])
    watch = Stopwatch()
    t0 = time.perf_counter()

    def progress(line: str) -> None:  # quiet for plans of a second or two
        if time.perf_counter() - t0 > 2.0:
            print(f"  {time.perf_counter() - t0:6.1f} s  {line}", flush=True)

    show = plan_show(load_spec(args.spec), watch, progress, warn=lambda note: print(f"warning: {note}"))
    elapsed = time.perf_counter() - t0
    data = show_bytes(show, args.output)
    with atomic_path(args.output, "-o", [args.spec]) as tmp:
        tmp.write_bytes(data)
    sep = show.separation
    split = ", ".join(f"{k} {v:.2f} s" for k, v in watch.seconds.items())
    print(
        f"{show.name}: {show.drones} drones, {show.duration_s:.1f} s show, min separation {sep.min_distance_m:.2f} m "
        f"(drones {sep.pair[0] + 1} and {sep.pair[1] + 1} at t = {sep.time_s:.1f} s), planned in {elapsed:.2f} s ({split}) -> {args.output}"
    )
    if show.repaired:
        print(f"repaired transitions: {', '.join(show.repaired)}")
    return 0


#: Violations printed by ``dls check`` (``--json`` has more).
SHOWN = 20


def cmd_check(args: argparse.Namespace) -> int:
    import json

    from planner.audit import MAX_LISTED, check_report

    report = check_report(load_show(args.show))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{report['name']}: {report['drones']} drones, {report['duration_s']:.1f} s")
        a, b = report["min_separation_pair"]
        print(
            f"  closest approach: drones {a} and {b}, {report['min_separation_m']:.3f} m apart at "
            f"t = {report['min_separation_time_s']:.2f} s (limit {report['separation_limit_m']:g} m)"
        )
        print(
            f"  fastest {report['max_speed_xy_mps']:.2f} m/s horizontally and {report['max_speed_z_mps']:.2f} m/s "
            f"vertically; largest acceleration {report['max_accel_mps2']:.2f} m/s^2, jerk {report['max_jerk_mps3']:.2f} m/s^3"
        )
        shown, total = report["violations"][:SHOWN], report["violation_count"]
        for v in shown:
            print(f"  violation: {v['message']}")
        if total > len(shown):
            print(
                f"  ... {len(shown)} of {total} violations shown; dls check --json lists up to {MAX_LISTED} of each kind"
            )
        print("  OK: meets its limits" if not total else f"  FAILED: {total} violation{'s' * (total != 1)}")
    return 1 if report["violations"] else 0


def _read(path: Path) -> bytes:
    from planner.readers import read_bytes

    return read_bytes(path, "an existing, readable file")


def load_show(path: Path):
    from planner import showfile

    return showfile.loads(_read(path), str(path))


def _origin(text: str) -> tuple[float, float, float]:
    from planner.frame import RANGES

    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not LAT,LON,ALT (e.g. 47.397742,8.545594,488)") from None
    for value, key in zip((lat, lon, alt), ("origin_lat_deg", "origin_lon_deg", "origin_alt_m")):
        lo, hi = RANGES[key]
        if not (math.isfinite(value) and lo <= value <= hi):
            raise argparse.ArgumentTypeError(
                f"{text!r}: latitude -90..90, longitude -180..180 degrees and altitude -500..9000 m AMSL"
            )
    return lat, lon, alt


def add_placing(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--origin",
        type=_origin,
        metavar="LAT,LON,ALT",
        help="put the show frame's origin here (degrees, degrees, m AMSL): a show file with no location needs it",
    )
    p.add_argument(
        "--heading",
        type=number(-360, 360, unit="degrees"),
        help="with --origin: the compass direction of +y (away from the audience), degrees",
    )


def placed(show, args: argparse.Namespace, path: Path, needed: str | None = None):
    """The show where ``--origin``/``--heading`` put it; a show with no location on Earth is
    refused where ``needed`` names what needs one (flying, a geofence in latitude and longitude)."""
    from dataclasses import replace

    from planner.frame import Frame

    origin, heading = getattr(args, "origin", None), getattr(args, "heading", None)
    if origin is not None:
        kept = show.frame.heading_deg if show.frame else 0.0
        show = replace(show, frame=Frame(*origin, kept if heading is None else heading))
    elif heading is not None:
        if show.frame is None:
            raise InputError(f"--heading: {path} gives no location on Earth; give --origin LAT,LON,ALT with it")
        show = replace(show, frame=replace(show.frame, heading_deg=heading))
    if show.frame is None and needed:
        raise InputError(
            f"{path}: the show gives no location on Earth, and {needed} needs one; "
            "place it with --origin LAT,LON,ALT --heading DEG"
        )
    return show


def placing_argv(args: argparse.Namespace) -> list[str]:
    """``--origin``/``--heading`` as given, for a child process that loads the same show."""
    out = []
    if getattr(args, "origin", None) is not None:
        out += ["--origin", ",".join(repr(v) for v in args.origin)]
    if getattr(args, "heading", None) is not None:
        out += ["--heading", repr(args.heading)]
    return out


def cmd_export(args: argparse.Namespace) -> int:
    from gcs.files import atomic_path, check_output
    from planner import qgc, skybrush

    check_output(args.output, "-o", [args.show])
    show = placed(load_show(args.show), args, args.show, "a QGroundControl plan" if args.format == "qgc-plan" else None)
    if args.format == "skyc":
        data = skybrush.write_skyc(show)
    elif args.format == "skybrush-csv":
        rows = show.drones * (show.duration_s * args.rate + 2)
        if rows > MAX_EXPORT_ROWS:
            fits = max(0.01, (MAX_EXPORT_ROWS / show.drones - 2) / show.duration_s)
            raise InputError(
                f"--rate {args.rate:g}: {show.drones} drones x {show.duration_s:.0f} s make {rows:.0f} CSV rows, more "
                f"than dls writes ({MAX_EXPORT_ROWS}); give --rate {math.floor(fits * 100) / 100:g} or less"
            )
        data = skybrush.write_csv(show, args.rate)
    else:
        data = qgc.write_plan(show.geofence, show.frame)
    with atomic_path(args.output, "-o", [args.show]) as tmp:
        tmp.write_bytes(data)
    print(f"{show.name}: {show.drones} drones -> {args.output} ({args.format})")
    return 0


def cmd_import(args: argparse.Namespace) -> int:

    from gcs.files import atomic_path, check_output
    from planner import qgc, skybrush
    from planner.geofence import fence_violations

    inputs = [args.path, args.fence]
    check_output(args.output, "-o", inputs)
    suffix = Path(args.path).suffix.lower()
    if suffix not in (".skyc", ".zip"):
        raise InputError(f"{args.path}: unknown show type {suffix!r}; give a Skybrush .skyc or a Skybrush CSV .zip")
    data = _read(args.path)
    show = skybrush.read_skyc(data, str(args.path)) if suffix == ".skyc" else skybrush.read_csv(data, str(args.path))
    show = placed(show, args, args.path, "--fence (a plan in latitude and longitude)" if args.fence else None)
    if args.fence:
        fence = qgc.read_plan(_read(args.fence), str(args.fence), show.frame, show.geofence.max_altitude_m)
        show = skybrush.with_given_fence(show, fence)
    out = show_bytes(show, args.output)
    with atomic_path(args.output, "-o", inputs) as tmp:
        tmp.write_bytes(out)
    print(
        f"{show.name}: {show.drones} drones, {show.duration_s:.1f} s, min separation {show.separation.min_distance_m:.2f} m -> {args.output}"
    )
    for problem in fence_violations(show.trajectory, show.geofence):
        print(f"warning: {problem}")
    return 0


def cmd_preview(args: argparse.Namespace) -> int:
    from gcs.files import check_folder
    from gcs.preview import render_preview

    check_folder(args.output, "-o")
    show = load_show(args.show)
    for path in render_preview(show, args.output, gif=not args.no_animation):
        print(path)
    return 0


def shard_range(shard: str | None, n: int) -> tuple[int, int]:
    """Vehicles [first, last) of shard "K/COUNT" (1-based) of an n-vehicle fleet."""
    if not shard:
        return 0, n
    try:
        k, count = (int(x) for x in shard.split("/"))
    except ValueError:
        k = count = 0
    if not 1 <= k <= count <= n:
        raise InputError(f"--shard {shard}: give K/COUNT with 1 <= K <= COUNT <= {n}, e.g. 2/4")
    return (k - 1) * n // count, k * n // count


def cmd_sim(args: argparse.Namespace) -> int:
    from fleet.networks import sim_ids
    from fleet.sim.px4 import SimFleet

    if args.offline:
        return sim_offline(placed(load_show(args.offline), args, args.offline, "the simulator"))

    n, placement = args.drones, {}
    if args.spares and not args.show:
        raise InputError("--spares stands vehicles on a show's spare spots: give it with --show SHOW")
    if args.show:
        from fleet.simulated import placement_for_show

        show = placed(load_show(args.show), args, args.show, "the simulator")
        n, placement = show.drones + args.spares, placement_for_show(show, args.spares)
    for flag, port in (("--base-port", args.base_port), ("--bind-port", args.bind_port)):
        if port and port + n - 1 > 65535:
            raise InputError(f"{flag} {port}: {n} vehicles need ports up to {port + n - 1}; give at most {65536 - n}")
    first, last = shard_range(args.shard, n)
    if "homes_ned_m" in placement:
        placement["homes_ned_m"] = placement["homes_ned_m"][first:last]
    n = last - first
    binds = [args.bind_port + first + i for i in range(n)] if args.bind_port else None
    remotes = [args.base_port + first + i for i in range(n)] if args.base_port else None
    try:
        fleet = SimFleet(
            n,
            bind_ports=binds,
            remote_ports=remotes,
            speed=args.speed,
            stream_scale=args.stream_scale,
            sysids=[d.sysid for d in sim_ids(first + n)[first:]],
            flight_log=False,  # nobody reads it from outside the process
            gps=args.gps,
            **placement,
        )
    except OSError as exc:
        raise InputError(
            f"cannot open the vehicles' UDP ports ({exc}); choose other ports with --bind-port/--base-port"
        ) from None
    # Everything made so far lives as long as the process: full collections skip it (walking it
    # stalled 50 vehicles 0.1-0.2 s).
    import gc

    gc.freeze()
    with fleet:
        for k, (sysid, port) in enumerate(fleet.endpoints):
            where = (
                f"-> GCS 127.0.0.1:{remotes[k]}  (MAVSDK: udpin://0.0.0.0:{remotes[k]})"
                if remotes
                else f"(MAVSDK: udpout://127.0.0.1:{port})"
            )
            print(f"vehicle {sysid}: udp 127.0.0.1:{port} {where}")
        print("running; Ctrl-C to stop", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            print("stopped")
    return 0


def sim_offline(show) -> int:
    """Fly a show through the 6-DOF dynamics without MAVLink; tracking error per drone."""
    from fleet.sim.offline import fly_offline

    t0 = time.perf_counter()
    flight = fly_offline(show)
    wall = time.perf_counter() - t0
    print(
        f"{show.name}: {show.drones} drones, {show.duration_s:.1f} s show simulated in {wall:.1f} s; "
        f"min flown separation {flight.min_separation_m:.2f} m"
    )
    print(f"{'slot':>5} {'rms m':>7} {'max m':>7}")
    for j, (rms, worst) in enumerate(zip(flight.rms_error_m, flight.max_error_m)):
        print(f"{j:>5} {rms:>7.3f} {worst:>7.3f}")
    return 0


def fleet_lights(args: argparse.Namespace):
    """The fleet's light channels: ``--lights-config`` (default: the built-in wiring, as
    configs/lights.toml gives it), every drone switched to ``--lights`` when given."""
    from fleet.lights import Lights, load_lights

    lights = read_config(args.lights_config, "a [lights] table", load_lights) if args.lights_config else Lights()
    return lights.with_kind(args.lights) if args.lights else lights


def read_config(path: Path, table: str, load):
    """A fleet configuration file (TOML, at most 1 MiB) read by ``load(text, source)``."""
    from planner.readers import read_bytes

    raw = read_bytes(path, f"a TOML file with {table}", limit=2**20)
    return load(raw.decode("utf-8", errors="replace"), str(path))


def connect_links(groups: list[list[str]] | None) -> tuple[list[str], list[int]]:
    """``--connect`` groups, one per MAVLink network, as (URLs, network of each), port ranges
    written out; a network past its id space, or a link given twice, is refused."""
    from fleet.networks import MAX_IDS_PER_NETWORK, expand_urls

    urls, networks = [], []
    for network, group in enumerate(groups or []):
        try:
            links = expand_urls(group)
        except ValueError as exc:
            raise InputError(f"--connect {exc}") from None
        if len(links) > MAX_IDS_PER_NETWORK:
            raise InputError(
                f"--connect: network {network} has {len(links)} links, more than its {MAX_IDS_PER_NETWORK} system ids; "
                "put the rest on another network with a further --connect"
            )
        urls += links
        networks += [network] * len(links)
    if len(set(urls)) < len(urls):
        twice = next(u for u in urls if urls.count(u) > 1)
        raise InputError(f"--connect: {twice} is given twice; give each link once")
    return urls, networks


def cmd_fly(args: argparse.Namespace) -> int:
    from fleet.networks import sim_ids
    from gcs.files import check_folder
    from gcs.fly import ScriptedEvent, fly_show

    check_folder(args.out, "-o")
    events = [ScriptedEvent.parse(e) for e in args.event]
    if args.recover and (args.sim or args.workers or events):
        raise InputError("--recover takes over drones already flying: give it with --connect only")
    if not args.sim and not args.connect:
        raise InputError("give --sim to fly simulated drones, or --connect with one MAVSDK URL per drone")
    if args.wait and (args.recover or events):
        raise InputError("--wait lets a client start the show: give it without --recover and --event")
    from fleet.vehicle_params import load_envelope

    envelope = read_config(args.envelope, "an [envelope] table", load_envelope) if args.envelope else None
    lights = fleet_lights(args)
    show = placed(load_show(args.show), args, args.show, "flying")
    urls, networks = connect_links(args.connect)
    simulated = [d.number for d in sim_ids(show.drones + args.spares)] if args.sim else None
    for e in events:
        e.check(show, simulated)
    if args.time_scale != 1.0 and not args.sim:
        raise InputError("--time-scale slows the simulator with the show: give it with --sim (PX4 runs in real time)")
    if args.spares and not args.sim:
        raise InputError("--spares stands simulated spares: give it with --sim (with --connect, add their URLs)")
    if urls and len(urls) < show.drones:
        raise InputError(
            f"--connect: {len(urls)} URL{'s' * (len(urls) != 1)} for a {show.drones}-drone show; "
            f"give one MAVSDK URL per drone (more are spares)"
        )
    return fly_show(
        show,
        args.show,
        args.out,
        urls=urls,
        networks=networks,
        sim=args.sim,
        rate_hz=args.rate,
        workers=args.workers,
        events=events,
        recover=args.recover,
        envelope=envelope,
        control=args.control,
        wait=args.wait,
        bubble_m=args.bubble,
        spares=args.spares,
        auto_swap=not args.no_auto_swap,
        spares_aloft=args.spares_aloft,
        sim_argv=placing_argv(args),
        lights=lights,
        light_test=args.light_test,
        time_scale=args.time_scale,
    )


def cmd_gcs(args: argparse.Namespace) -> int:
    """The console: attach to a running service, or start one (``dls fly --wait``) in its own
    session first, so that closing the console never ends the show."""
    import subprocess

    from gcs.console.app import run_console
    from gcs.files import check_folder
    from gcs.fly import CONTROL_SOCKET

    if args.attach:
        if args.show or args.sim or args.connect:
            raise InputError("--attach joins a running flight: give it without a show, --sim or --connect")
        return run_console(args.attach)
    if args.show is None or not (args.sim or args.connect):
        raise InputError("give --attach SOCKET, or a show with --sim or --connect URL ... to start a flight")
    check_folder(args.out, "-o")
    placed(load_show(args.show), args, args.show, "flying")  # bad input is refused here, not in the background
    args.out.mkdir(parents=True, exist_ok=True)
    socket_path = args.out / CONTROL_SOCKET
    argv = [sys.executable, "-m", "gcs.cli", "fly", str(args.show), "--wait", "-o", str(args.out), *placing_argv(args)]
    argv += ["--sim"] if args.sim else [a for group in args.connect for a in ("--connect", *group)]
    with open(args.out / "fly.log", "ab") as log:
        subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    print(
        f"fleet service starting: {socket_path} (log {args.out / 'fly.log'}); dls gcs --attach {socket_path} rejoins it"
    )
    return run_console(socket_path)


def cmd_demo(args: argparse.Namespace) -> int:
    from gcs.demo import run_demo
    from gcs.files import check_folder

    check_folder(args.out, "--out")
    return run_demo(args.spec, args.out, fly=not args.no_fly)


def cmd_artwork(args: argparse.Namespace) -> int:
    from gcs.artwork import write_emblem

    print(f"picture: {write_emblem(args.output)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="dls", description="Plan and fly drone light shows.")
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="our own diagnostics on stderr: -v what the fleet decides, -vv its details (MAVSDK's log stays in the "
        "flight's folder)",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    f = sub.add_parser(
        "formation", help="make goal points from text, a shape, a picture, an SVG, a 3D model or a point file"
    )
    f.add_argument("kind", choices=KINDS)
    f.add_argument("source", help="the text, a shape or built-in model name, or a file path")
    n = f.add_mutually_exclusive_group(required=False)
    n.add_argument("--count", "-n", type=number(1, MAX_DRONES, whole=True), help="exact number of drones")
    n.add_argument(
        "--spacing", type=number(above=0, hi=MAX_SIZE_M, unit="m"), help="as many drones as fit at this spacing [m]"
    )
    f.add_argument(
        "--size",
        type=number(above=0, hi=MAX_SIZE_M, unit="m"),
        default=None,
        help="the drones' largest extent [m] (default 10; point files keep theirs)",
    )
    f.add_argument("--center", type=_triple, default=None, help="x,y,z of the centre [m], show frame")
    f.add_argument("--plane", choices=PLANES, default="vertical", help="for 2D sources")
    f.add_argument("--yaw", type=number(-360, 360), default=0.0, help="degrees about z")
    f.add_argument("--pitch", type=number(-360, 360), default=0.0, help="degrees about x")
    f.add_argument("--roll", type=number(-360, 360), default=0.0, help="degrees about y")
    f.add_argument("--fill", choices=FILL_CHOICES, default=None)
    f.add_argument("--font", help="TrueType/OpenType file or family name (default DejaVu Sans)")
    f.add_argument("--pixels", choices=PIXEL_SELECTIONS, default="foreground")
    f.add_argument("--threshold", type=number(0, 1), default=None, help="pixel selection level, 0-1")
    f.add_argument("--color", type=_color, default=(255, 255, 255))
    f.add_argument(
        "--min-spacing",
        type=number(MIN_SEPARATION_M, 50, unit="m"),
        default=1.5,
        help="refuse if any two drones are closer [m]",
    )
    f.add_argument("--seed", type=number(0, 2**32 - 1, whole=True), default=0)
    f.add_argument("--name", default=None)
    f.add_argument("-o", "--output", type=Path, required=True, help="CSV of x,y,z,r,g,b")
    f.add_argument("--preview", type=Path, help="PNG picture of the formation")
    f.set_defaults(run=cmd_formation)

    p = sub.add_parser("plan", help="plan a show spec: assignment, trajectories, LEDs, certificate")
    p.add_argument("spec", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="show file to write (.dls)")
    p.set_defaults(run=cmd_plan)

    c = sub.add_parser("check", help="re-certify a show file: separation, speeds, accelerations, jerk")
    c.add_argument("show", type=Path)
    c.add_argument("--json", action="store_true")
    c.set_defaults(run=cmd_check)

    e = sub.add_parser(
        "export", help="write a show as Skybrush .skyc, Skybrush CSV (ZIP) or a QGroundControl geofence .plan"
    )
    e.add_argument("show", type=Path)
    e.add_argument("--format", choices=("skyc", "skybrush-csv", "qgc-plan"), required=True)
    e.add_argument(
        "--rate", type=number(above=0, hi=MAX_EXPORT_RATE_HZ, unit="Hz"), default=4.0, help="CSV samples per second"
    )
    e.add_argument("-o", "--output", type=Path, required=True)
    add_placing(e)
    e.set_defaults(run=cmd_export)

    i = sub.add_parser("import", help="read a Skybrush .skyc or CSV ZIP into our show file")
    i.add_argument("path", type=Path)
    i.add_argument("--fence", type=Path, help="QGroundControl .plan whose geofence the show gets")
    i.add_argument("-o", "--output", type=Path, required=True)
    add_placing(i)
    i.set_defaults(run=cmd_import)

    v = sub.add_parser("preview", help="pictures of a show: formations, paths, charts, animation")
    v.add_argument("show", type=Path)
    v.add_argument("-o", "--output", type=Path, required=True, help="folder for the pictures")
    v.add_argument("--no-animation", action="store_true")
    v.set_defaults(run=cmd_preview)

    s = sub.add_parser("sim", help="run a fleet of simulated PX4-like vehicles until interrupted")
    s.add_argument("--drones", type=number(1, MAX_DRONES, whole=True), default=4)
    s.add_argument(
        "--base-port",
        type=number(0, 65535, whole=True),
        default=14540,
        help="vehicle i writes to this port + i, like PX4 SITL (0: only answer)",
    )
    s.add_argument(
        "--bind-port",
        type=number(0, 65535, whole=True),
        default=0,
        help="vehicle i listens on this port + i (0: the OS chooses)",
    )
    s.add_argument("--speed", type=number(above=0, hi=100), default=1.0, help="simulated seconds per wall second")
    s.add_argument("--show", type=Path, help="stand the vehicles on this show's ground slots")
    s.add_argument(
        "--spares",
        type=number(0, MAX_DRONES, whole=True),
        default=0,
        help="with --show: this many more vehicles on the spare spots beside the grid",
    )
    s.add_argument(
        "--stream-scale", type=number(above=0, hi=10), default=1.0, help="telemetry rates as a fraction of PX4's"
    )
    s.add_argument(
        "--gps",
        choices=("rtk", "float", "3d"),
        default="rtk",
        help="every vehicle's fix: RTK fixed (show drones), RTK float, or a plain 3D fix as PX4 SITL's",
    )
    s.add_argument(
        "--shard", metavar="K/COUNT", help="run only the K-th of COUNT equal parts of the fleet (one process each)"
    )
    s.add_argument(
        "--offline",
        type=Path,
        metavar="SHOW",
        help="fly this show through the dynamics without MAVLink and report tracking error",
    )
    add_placing(s)
    s.set_defaults(run=cmd_sim)

    fl = sub.add_parser("fly", help="fly a show file over MAVSDK: real drones or PX4 SITL (--connect), or --sim N")
    fl.add_argument("show", type=Path)
    fl.add_argument(
        "--connect",
        nargs="+",
        action="append",
        metavar="URL",
        help="one MAVSDK URL per drone, e.g. udpin://0.0.0.0:14540, or a port range (udpin://0.0.0.0:14540-14739); "
        "repeat --connect for each further MAVLink network (an id space of its own)",
    )
    fl.add_argument("--sim", action="store_true", help="start simulated drones on the show's slots in another process")
    fl.add_argument(
        "--spares",
        type=number(0, MAX_DRONES, whole=True),
        default=0,
        help="with --sim: this many simulated spares beside the grid (with --connect, URLs past the show's "
        "drone count are spares)",
    )
    fl.add_argument(
        "--no-auto-swap",
        action="store_true",
        help="a drone taken out mid-show leaves a hole; spares join only on the operator's swap",
    )
    fl.add_argument(
        "--spares-aloft",
        action="store_true",
        help="spares take off with the show and wait dark behind it at its formations' height (else at the "
        "staging layer above their spots; where that is certified), joining a hole in seconds",
    )
    fl.add_argument(
        "--rate", type=number(5, 100, unit="Hz"), default=20.0, help="setpoints per second (PX4 needs more than 2)"
    )
    fl.add_argument(
        "--envelope",
        type=Path,
        help="TOML with the most preflight may set on PX4's motion limits (default: configs/envelope.toml's values)",
    )
    fl.add_argument(
        "--workers",
        type=number(1, 64, whole=True),
        help="GCS worker processes sharing the MAVSDK sessions (default: one per 50 drones, none up to 50)",
    )
    fl.add_argument("-o", "--out", type=Path, default=Path("out/flight"), help="folder for the flight report")
    fl.add_argument(
        "--recover",
        action="store_true",
        help="drones are still in the air from a GCS that was lost: take them over and bring them down on a "
        "certified way",
    )
    fl.add_argument(
        "--event",
        action="append",
        default=[],
        metavar="KIND@T",
        help="a scripted command at T seconds after the start: pause@T, resume@T, abort@T (the certified way "
        "down, as Ctrl-C), land:SYSID@T, swap:SYSID@T (it leaves, a spare takes its slot), keep:SYSID@T (no spare for its slot), "
        "motor|battery|link|gps:SYSID@T (a fault through PX4's failure injection); repeat for more",
    )
    fl.add_argument(
        "--bubble",
        type=number(0, 50, unit="m"),
        metavar="M",
        help="radius each drone must stay within of its plan, or it is taken out (default: what the show's "
        "certificate allows above a 0.8 m clearance; 0 turns the layer off)",
    )
    fl.add_argument(
        "--control",
        type=Path,
        help="Unix socket for the console and scripts to command the flight (default: control.sock in --out)",
    )
    fl.add_argument(
        "--wait",
        action="store_true",
        help="connect, preflight and start only when a client of the control socket says so (headless scripts)",
    )
    fl.add_argument(
        "--lights",
        choices=("actuator", "led-control", "none"),
        help="every drone's light channel: PX4's actuator-set outputs (stock PX4; the default), LED_CONTROL "
        "for an onboard consumer, or none",
    )
    fl.add_argument(
        "--lights-config",
        type=Path,
        metavar="FILE",
        help="TOML [lights] table: the actuator sets, output driver and outputs, value mapping, gamma, budget, and "
        "[lights.drone.SYSID] per drone (default: configs/lights.toml's values)",
    )
    fl.add_argument(
        "--time-scale",
        type=number(above=0, hi=1),
        default=1.0,
        metavar="S",
        help="with --sim: show seconds per real second, the simulator at the same speed (e.g. 0.25 for the 1,008- and "
        "1,588-drone shows on 2 cores); setpoints stay at --rate per show second",
    )
    fl.add_argument(
        "--light-test",
        action="store_true",
        help="after preflight, cycle red, green, blue, white and off on every light and read it back before the start",
    )
    add_placing(fl)
    fl.set_defaults(run=cmd_fly)

    g = sub.add_parser("gcs", help="the operator's console: attach to a flight, or start one and attach")
    g.add_argument("show", type=Path, nargs="?", help="a show file to fly (with --sim or --connect)")
    g.add_argument("--attach", type=Path, metavar="SOCKET", help="the control socket of a running dls fly")
    g.add_argument("--sim", action="store_true", help="fly simulated drones standing on the show's slots")
    g.add_argument(
        "--connect", nargs="+", action="append", metavar="URL", help="as dls fly: URLs per drone, --connect per network"
    )
    g.add_argument("-o", "--out", type=Path, default=Path("out/gcs"), help="the flight's folder")
    add_placing(g)
    g.set_defaults(run=cmd_gcs)

    d = sub.add_parser("demo", help="plan a built-in show, draw it and fly it in simulation (the README's main job)")
    d.add_argument("--spec", type=Path, default=Path("configs/shows/letters.toml"))
    d.add_argument("--out", type=Path, default=Path("out/demo"))
    d.add_argument("--no-fly", action="store_true", help="plan and draw only")
    d.set_defaults(run=cmd_demo)

    a = sub.add_parser("artwork", help="draw the project's own 449x591 picture used by configs/shows/picture.toml")
    a.add_argument("-o", "--output", type=Path, default=Path("configs/assets/emblem.png"))
    a.set_defaults(run=cmd_artwork)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.verbose:
        import logging

        logging.basicConfig(format="%(asctime)s %(name)s: %(message)s", stream=sys.stderr)  # others: warnings
        for ours in ("fleet", "gcs", "planner"):
            logging.getLogger(ours).setLevel(logging.DEBUG if args.verbose > 1 else logging.INFO)
    try:
        return args.run(args)
    except SeparationError as exc:
        print(f"dls: refused: {exc}", file=sys.stderr)
        return EXIT_UNSAFE
    except InputError as exc:
        print(f"dls: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("dls: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (dls check ... | head): nothing left to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
