"""Bad input, as users give it: every case ends with exit code 2 and one line on stderr that names
the file and field or the flag, no traceback, within 10 s and 1 GiB, with nothing written and every
input left as it was. Each case runs as its own process (tests/isolated.py)."""

from __future__ import annotations

import functools
import io
import json
import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from isolated import run_dls

SPEC = """
[show]
name = "tiny"
[fleet]
drones = 4
grid_spacing_m = 3.0
[[formation]]
kind = "shape"
shape = "circle"
drones = 4
size_m = 8
hold_s = 1
"""

Setup = Callable[[Path], None]


@dataclass(frozen=True)
class Case:
    argv: tuple[str, ...]
    expect: str  # what the one line must name: the file, the field or the flag
    files: dict[str, bytes | Setup] = field(default_factory=dict)


# --- good inputs, and bad variants of them ---------------------------------------------------------


def good_inputs() -> dict[str, bytes]:
    from PIL import Image

    from planner import qgc, showfile, skybrush
    from planner.show import plan_show
    from planner.spec import parse_spec

    show = plan_show(parse_spec(SPEC, Path("spec.toml")))
    png = io.BytesIO()
    picture = Image.new("RGBA", (40, 20), (255, 255, 255, 255))
    picture.paste((0, 0, 0, 255), (10, 5, 30, 15))
    picture.save(png, "PNG")
    return {
        "spec.toml": SPEC.encode(),
        "show.dls": showfile.dumps(show),
        "show.skyc": skybrush.write_skyc(show),
        "show.zip": skybrush.write_csv(show, 2.0),
        "fence.plan": qgc.write_plan(show.geofence, show.frame),
        "points.csv": b"x,y,z\n0,0,20\n3,0,20\n6,0,20\n9,0,20\n",
        "pic.png": png.getvalue(),
        "model.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
        "notes.txt": b"just some text\n",
    }


def _zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def _members(data: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return {n: z.read(n) for n in z.namelist()}


def spec(old: str, new: str) -> bytes:
    assert old in SPEC, old
    return SPEC.replace(old, new, 1).encode()


def dls(good, meta=None, **arrays) -> bytes:
    """The good show file with meta.json changed by ``meta`` and arrays replaced."""
    members = _members(good["show.dls"])
    doc = json.loads(members["meta.json"])
    if meta:
        meta(doc)
    members["meta.json"] = json.dumps(doc).encode()
    for name, value in arrays.items():
        if value is None:
            members.pop(f"{name}.npy")
        else:
            buf = io.BytesIO()
            np.save(buf, value)
            members[f"{name}.npy"] = buf.getvalue()
    return _zip(members)


def skyc(good, change) -> bytes:
    members = _members(good["show.skyc"])
    doc = json.loads(members["show.json"])
    change(doc)
    members["show.json"] = json.dumps(doc).encode()
    return _zip(members)


def set_in(path: str, value):
    """A change that sets doc[a][b][0]... (path "a.b.0") to value."""

    def change(doc):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        node = doc
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value

    return change


def csv_zip(*rows: str, name: str = "Drone 1.csv") -> bytes:
    header = "Time [msec],x [m],y [m],z [m],Red,Green,Blue\n"
    return _zip({name: (header + "\n".join(rows) + "\n").encode()})


def plan(obj) -> bytes:
    return json.dumps(obj).encode()


def fence(good, change) -> bytes:
    doc = json.loads(good["fence.plan"])
    change(doc)
    return json.dumps(doc).encode()


def bomb(name: str, as_file: str) -> Setup:
    """A small ZIP whose one member expands to 300 MiB of zeros (made when a test needs it)."""
    return lambda d: (d / as_file).write_bytes(_bomb(name))


@functools.cache
def _bomb(name: str) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z, z.open(name, "w", force_zip64=True) as fh:
        block = bytes(2**20)
        for _ in range(300):
            fh.write(block)
    return buf.getvalue()


def huge_picture(folder: Path) -> None:
    """A 20000 x 20000 picture in a small PNG file (a decompression bomb for a careless reader)."""
    (folder / "big.png").write_bytes(_huge_png())


@functools.cache
def _huge_png() -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("1", (20000, 20000)).save(buf, "PNG")
    return buf.getvalue()


def fifo(name: str) -> Setup:
    return lambda d: os.mkfifo(d / name)


def folder(name: str) -> Setup:
    return lambda d: (d / name).mkdir()


def symlink(name: str, target: str) -> Setup:
    return lambda d: (d / name).symlink_to(target)


# --- the corpus --------------------------------------------------------------------------------------

FORM = ("formation", "text", "HI", "-n", "4", "-o", "out.csv")


def formation(*extra: str) -> tuple[str, ...]:
    return (*FORM, *extra)


def cases(good) -> dict[str, Case]:
    c: dict[str, Case] = {}

    # Command-line numbers and choices: the flag is named.
    for flag, values in {
        "--size": ["nan", "inf", "-5", "0", "1e9", "abc"],
        "--center": ["nan,0,20", "1,2", "a,b,c", "0,0,1e300", "0,0,inf"],
        "--yaw": ["nan", "1e9"],
        "--pitch": ["inf"],
        "--roll": ["abc"],
        "--min-spacing": ["0", "-1", "nan", "1000"],
        "--threshold": ["-1", "2", "nan"],
        "--seed": ["-1", "abc", "1e30", "99999999999"],
        "--color": ["notacolour", "#12345", "300,0,0"],
        "--plane": ["diagonal"],
        "--fill": ["bogus"],
        "--pixels": ["bogus"],
    }.items():
        for v in values:
            c[f"flag{flag}={v}"] = Case(formation(flag, v), flag)
    for v in ["0", "-3", "10000000", "1.5", "abc"]:
        c[f"flag--count={v}"] = Case(("formation", "text", "HI", "--count", v, "-o", "out.csv"), "--count")
    for v in ["0", "-1", "nan", "1e9"]:
        c[f"flag--spacing={v}"] = Case(("formation", "text", "HI", "--spacing", v, "-o", "out.csv"), "--spacing")
    c["flag-spacing-tiny-huge"] = Case(
        ("formation", "shape", "circle", "--spacing", "0.2", "--min-spacing", "0.2", "--size", "1500", "-o", "o.csv"),
        "--spacing",
    )
    c["flag-count-and-spacing"] = Case(formation("--spacing", "2"), "--spacing")
    c["flag-unknown"] = Case(formation("--sizee", "3"), "--sizee")
    c["flag-no-output"] = Case(("formation", "text", "HI", "-n", "4"), "-o")
    c["flag-unknown-kind"] = Case(("formation", "hologram", "HI", "-o", "o.csv"), "kind")
    c["flag-unknown-command"] = Case(("fly-now", "show.dls"), "fly-now")
    c["flag-size-does-not-fit"] = Case(
        ("formation", "text", "HELLO", "-n", "40", "--size", "3", "-o", "o.csv"), "--size"
    )

    # Formation sources.
    c["text-blank"] = Case(("formation", "text", "   ", "-n", "4", "-o", "o.csv"), "text")
    c["text-empty"] = Case(("formation", "text", "", "-n", "4", "-o", "o.csv"), "text")
    c["text-emoji"] = Case(("formation", "text", "GO 🚀", "-n", "4", "-o", "o.csv"), "U+1F680")
    c["text-control"] = Case(("formation", "text", "A\x07B", "-n", "4", "-o", "o.csv"), "U+0007")
    c["text-too-long"] = Case(("formation", "text", "A" * 300, "-n", "4", "-o", "o.csv"), "300 characters")
    c["font-missing-file"] = Case(formation("--font", "nope.ttf"), "nope.ttf")
    c["font-folder"] = Case(formation("--font", "d"), "folder", {"d": folder("d")})
    c["picture-megapixels"] = Case(
        ("formation", "picture", "big.png", "-n", "4", "-o", "o.csv"), "megapixels", {"big.png": huge_picture}
    )
    c["font-unknown-family"] = Case(formation("--font", "No Such Family"), "No Such Family")
    c["font-not-a-font"] = Case(formation("--font", "fake.ttf"), "fake.ttf", {"fake.ttf": b"not a font"})
    c["shape-unknown"] = Case(("formation", "shape", "hexagram", "-n", "4", "-o", "o.csv"), "hexagram")
    c["mesh-unknown-model"] = Case(("formation", "mesh", "spaceship", "-n", "4", "-o", "o.csv"), "spaceship")
    c["mesh-bad-suffix"] = Case(("formation", "mesh", "notes.txt", "-n", "4", "-o", "o.csv"), "notes.txt")
    c["mesh-garbage"] = Case(
        ("formation", "mesh", "bad.obj", "-n", "4", "-o", "o.csv"), "bad.obj", {"bad.obj": b"\x00\x01garbage\xff"}
    )
    c["mesh-fill"] = Case(("formation", "mesh", "sphere", "-n", "4", "--fill", "outline", "-o", "o.csv"), "--fill")
    c["picture-missing"] = Case(("formation", "picture", "nope.png", "-n", "4", "-o", "o.csv"), "nope.png")
    c["picture-text"] = Case(("formation", "picture", "notes.txt", "-n", "4", "-o", "o.csv"), "notes.txt")
    c["picture-folder"] = Case(("formation", "picture", "d", "-n", "4", "-o", "o.csv"), "d", {"d": folder("d")})
    c["picture-too-many"] = Case(("formation", "picture", "pic.png", "-n", "5000", "-o", "o.csv"), "--size")
    c["svg-invalid"] = Case(("formation", "svg", "x.svg", "-n", "4", "-o", "o.csv"), "x.svg", {"x.svg": b"<svg><path"})
    c["svg-empty"] = Case(
        ("formation", "svg", "x.svg", "-n", "4", "-o", "o.csv"),
        "x.svg",
        {"x.svg": b'<svg xmlns="http://www.w3.org/2000/svg"></svg>'},
    )
    for name, body in {
        "nan": b"0,0,20\nnan,0,20\n",
        "words": b"0,0,20\n1,zero,20\n",
        "ragged": b"0,0,20\n1,2\n",
        "two-columns": b"0,0\n1,1\n",
        "colour-300": b"0,0,20,300,0,0\n3,0,20,0,0,0\n",
        "colour-negative": b"0,0,20,-1,0,0\n3,0,20,0,0,0\n",
        "empty": b"",
        "binary": b"\x00\x01\x02\xff\xfe",
        "duplicate": b"0,0,20\n0,0,20\n",
    }.items():
        c[f"points-{name}"] = Case(("formation", "points", "p.csv", "-o", "o.csv"), "p.csv", {"p.csv": body})

    # Outputs that must not be written.
    c["out-folder"] = Case(formation()[:-1] + ("d",), "-o d", {"d": folder("d")})
    c["out-below-a-file"] = Case(formation()[:-1] + ("notes.txt/o.csv",), "notes.txt")
    c["out-device"] = Case(formation()[:-1] + ("/dev/null",), "device")
    c["out-fifo"] = Case(formation()[:-1] + ("f",), "pipe", {"f": fifo("f")})
    c["out-is-input-points"] = Case(("formation", "points", "points.csv", "-o", "points.csv"), "input")
    c["out-symlink-to-input"] = Case(
        ("formation", "points", "points.csv", "-o", "link.csv"),
        "input",
        {"link.csv": symlink("link.csv", "points.csv")},
    )
    c["out-preview-is-output"] = Case(formation("--preview", "out.csv"), "--preview")
    c["out-plan-over-spec"] = Case(("plan", "spec.toml", "-o", "spec.toml"), "input")
    c["out-export-over-show"] = Case(("export", "show.dls", "--format", "skyc", "-o", "show.dls"), "input")
    c["out-import-over-skyc"] = Case(("import", "show.skyc", "-o", "show.skyc"), "input")
    c["out-import-over-fence"] = Case(("import", "show.skyc", "--fence", "fence.plan", "-o", "fence.plan"), "input")
    c["out-preview-into-file"] = Case(("preview", "show.dls", "-o", "notes.txt"), "notes.txt")
    c["out-fly-into-file"] = Case(("fly", "show.dls", "--sim", "-o", "notes.txt"), "notes.txt")
    c["out-demo-into-file"] = Case(("demo", "--spec", "spec.toml", "--out", "notes.txt"), "notes.txt")
    c["out-export-device"] = Case(("export", "show.dls", "--format", "skyc", "-o", "/dev/null"), "device")
    c["out-plan-folder"] = Case(("plan", "spec.toml", "-o", "."), "folder")

    # Show specs: the file and the key are named.
    plan_cmd = ("plan", "s.toml", "-o", "out.dls")
    for name, text in {
        "drones-huge": spec("drones = 4\ngrid", "drones = 10000000\ngrid"),
        "drones-zero": spec("drones = 4\ngrid", "drones = 0\ngrid"),
        "drones-text": spec("drones = 4\ngrid", 'drones = "four"\ngrid'),
        "drones-fraction": spec("drones = 4\ngrid", "drones = 4.5\ngrid"),
        "hold-huge": spec("hold_s = 1", "hold_s = 1e9"),
        "hold-negative": spec("hold_s = 1", "hold_s = -1"),
        "hold-nan": spec("hold_s = 1", "hold_s = nan"),
        "jerk-tiny": spec("[fleet]", "[limits]\nj_mps3 = 1e-9\n[fleet]"),
        "speed-nan": spec("[fleet]", "[limits]\nv_xy_mps = nan\n[fleet]"),
        "accel-inf": spec("[fleet]", "[limits]\na_mps2 = inf\n[fleet]"),
        "separation-zero": spec("[fleet]", "[limits]\nmin_separation_m = 0\n[fleet]"),
        "separation-negative": spec("[fleet]", "[limits]\nmin_separation_m = -1\n[fleet]"),
        "downwash-below-one": spec("[fleet]", "[limits]\ndownwash_ratio = 0.5\n[fleet]"),
        "limits-unknown": spec("[fleet]", "[limits]\nmax_speed = 3\n[fleet]"),
        "size-huge": spec("size_m = 8", "size_m = 1e9"),
        "size-negative": spec("size_m = 8", "size_m = -1"),
        "size-text": spec("size_m = 8", 'size_m = "big"'),
        "center-huge": spec("size_m = 8", "size_m = 8\ncenter_m = [1e300, 0, 0]"),
        "center-nan": spec("size_m = 8", "size_m = 8\ncenter_m = [nan, 0, 20]"),
        "center-short": spec("size_m = 8", "size_m = 8\ncenter_m = [0, 20]"),
        "latitude-200": spec("[fleet]", "[frame]\norigin_lat_deg = 200\n[fleet]"),
        "longitude-500": spec("[fleet]", "[frame]\norigin_lon_deg = -500\n[fleet]"),
        "heading-nan": spec("[fleet]", "[frame]\nheading_deg = nan\n[fleet]"),
        "takeoff-huge": spec("grid_spacing_m = 3.0", "grid_spacing_m = 3.0\ntakeoff_altitude_m = 1e6"),
        "grid-below-separation": spec("grid_spacing_m = 3.0", "grid_spacing_m = 0.5"),
        "grid-huge": spec("grid_spacing_m = 3.0", "grid_spacing_m = 1e9"),
        "unknown-key": spec("hold_s = 1", "hold_s = 1\nholdd = 2"),
        "no-fleet": spec("[fleet]\ndrones = 4\ngrid_spacing_m = 3.0", ""),
        "no-formation": SPEC.split("[[formation]]")[0].encode(),
        "formation-not-table": SPEC.split("[[formation]]")[0].encode() + b"formation = 5\n",
        "kind-unknown": spec('kind = "shape"', 'kind = "hologram"'),
        "shape-unknown": spec('shape = "circle"', 'shape = "hexagram"'),
        "text-blank": spec('kind = "shape"\nshape = "circle"', 'kind = "text"\ntext = "  "'),
        "text-emoji": spec('kind = "shape"\nshape = "circle"', 'kind = "text"\ntext = "🎆"'),
        "font-missing": spec('kind = "shape"\nshape = "circle"', 'kind = "text"\ntext = "A"\nfont = "no.ttf"'),
        "picture-missing": spec('kind = "shape"\nshape = "circle"', 'kind = "picture"\nfile = "none.png"'),
        "colour-unknown": spec("hold_s = 1", 'hold_s = 1\ncolor = "blurple"'),
        "colour-list-300": spec("hold_s = 1", "hold_s = 1\ncolor = [300, 0, 0]"),
        "threshold-5": spec("hold_s = 1", "hold_s = 1\nthreshold = 5"),
        "more-than-fleet": spec("drones = 4\nsize_m", "drones = 5\nsize_m"),
        "does-not-fit": spec("size_m = 8", "size_m = 2"),
        "name-number": spec('name = "tiny"', "name = 5"),
        "seed-negative": spec('name = "tiny"', 'name = "tiny"\nseed = -1'),
        "toml-syntax": b"[fleet\ndrones = 4\n",
        "binary": b"\x00\xff\xfe\x01" * 10,
        "not-utf8": b'[show]\nname = "\xff\xfe"\n',
    }.items():
        c[f"spec-{name}"] = Case(plan_cmd, "s.toml", {"s.toml": text})
    c["spec-missing"] = Case(("plan", "nope.toml", "-o", "o.dls"), "nope.toml")
    c["spec-folder"] = Case(("plan", "d", "-o", "o.dls"), "d", {"d": folder("d")})
    c["spec-demo-bad"] = Case(
        ("demo", "--spec", "s.toml", "--no-fly"), "s.toml", {"s.toml": spec("hold_s = 1", "hold_s = -1")}
    )

    # Our show files (.dls): check, export, preview, sim --offline, fly.
    def meta(path, value):
        return lambda d: set_in(path, value)(d)

    def drop(key):
        return lambda d: d.pop(key)

    for name, data in {
        "not-zip": b"PK not really a zip",
        "empty": b"",
        "no-meta": _zip({"slots_m.npy": b""}),
        "meta-not-json": _zip({"meta.json": b"{not json"}),
        "meta-list": _zip({"meta.json": b"[]"}),
        "meta-deep": _zip({"meta.json": b"[" * 100000 + b"]" * 100000}),
        "format": dls(good, meta("format", "other")),
        "version-99": dls(good, meta("version", 99)),
        "version-text": dls(good, meta("version", "1")),
        "limits-missing": dls(good, drop("limits")),
        "limits-nan": dls(good, meta("limits.v_xy_mps", float("nan"))),
        "limits-text": dls(good, meta("limits.a_mps2", "3")),
        "separation-zero": dls(good, meta("limits.min_separation_m", 0)),
        "separation-negative": dls(good, meta("limits.min_separation_m", -1.5)),
        "latitude-200": dls(good, meta("frame.origin_lat_deg", 200)),
        "frame-text": dls(good, meta("frame.heading_deg", "north")),
        "phases-not-list": dls(good, meta("phases", 5)),
        "phase-start-text": dls(good, meta("phases.0.start_s", "soon")),
        "phase-negative": dls(good, meta("phases.0.start_s", -5)),
        "stage-missing-array": dls(good, None, stage0_start_m=None),
        "stage-duration-huge": dls(good, meta("stages.1.duration_s", 1e9)),
        "stage-kind": dls(good, meta("stages.0.kind", "teleport")),
        "stages-not-list": dls(good, meta("stages", {"a": 1})),
        "slots-nan": dls(good, None, slots_m=np.full((4, 3), np.nan)),
        "slots-strings": dls(good, None, slots_m=np.array([["a", "b", "c"]] * 4)),
        "slots-shape": dls(good, None, slots_m=np.zeros((4, 2))),
        "slots-empty": dls(good, None, slots_m=np.zeros((0, 3))),
        "colours-300": dls(
            good,
            None,
            light_colors_rgb=np.full(
                (len(np.load(io.BytesIO(_members(good["show.dls"])["light_times_s.npy"]))), 4, 3), 300, np.int16
            ),
        ),
        "light-times-backwards": dls(good, None, light_times_s=np.array([5.0, 1.0, 0.0, 2.0])),
        "geofence-bad": dls(good, meta("geofence", {"polygons": 5})),
        "geofence-altitude": dls(good, meta("geofence.max_altitude_m", float("nan"))),
        "name-number": dls(good, meta("name", 5)),
    }.items():
        c[f"dls-{name}"] = Case(("check", "s.dls"), "s.dls", {"s.dls": data})
    bad = dls(good, meta("limits.min_separation_m", 0))
    c["dls-export-skyc"] = Case(("export", "s.dls", "--format", "skyc", "-o", "o.skyc"), "s.dls", {"s.dls": bad})
    c["dls-export-csv"] = Case(("export", "s.dls", "--format", "skybrush-csv", "-o", "o.zip"), "s.dls", {"s.dls": bad})
    c["dls-preview"] = Case(("preview", "s.dls", "-o", "pics"), "s.dls", {"s.dls": bad})
    c["dls-sim-offline"] = Case(("sim", "--offline", "s.dls"), "s.dls", {"s.dls": bad})
    c["dls-fly"] = Case(("fly", "s.dls", "--sim"), "s.dls", {"s.dls": bad})
    c["dls-missing"] = Case(("check", "nope.dls"), "nope.dls")
    c["dls-folder"] = Case(("check", "d"), "d", {"d": folder("d")})
    c["dls-spec-given"] = Case(("check", "spec.toml"), "spec.toml")

    # Skybrush .skyc: the archive and the field are named.
    for name, change in {
        "version-2": set_in("version", 2),
        "swarm-missing": lambda d: d.pop("swarm"),
        "swarm-list": set_in("swarm", []),
        "drones-empty": set_in("swarm.drones", []),
        "drones-not-list": set_in("swarm.drones", 5),
        "drone-not-object": set_in("swarm.drones.0", "drone"),
        "trajectory-missing": lambda d: d["swarm"]["drones"][0]["settings"].pop("trajectory"),
        "points-empty": set_in("swarm.drones.0.settings.trajectory.points", []),
        "point-time-text": set_in("swarm.drones.0.settings.trajectory.points.1.0", "later"),
        "point-time-nan": set_in("swarm.drones.0.settings.trajectory.points.1.0", float("nan")),
        "point-time-backwards": set_in("swarm.drones.0.settings.trajectory.points.2.0", 0.0),
        "point-time-huge": set_in("swarm.drones.0.settings.trajectory.points.1.0", 1e5),
        "point-time-negative": set_in("swarm.drones.0.settings.trajectory.points.0.0", -5.0),
        "takeoff-negative": set_in("swarm.drones.0.settings.trajectory.takeoffTime", -3.0),
        "takeoff-text": set_in("swarm.drones.0.settings.trajectory.takeoffTime", "now"),
        "coordinate-huge": set_in("swarm.drones.0.settings.trajectory.points.1.1", [1e300, 0, 10]),
        "position-short": set_in("swarm.drones.0.settings.trajectory.points.1.1", [1, 2]),
        "controls-three": set_in("swarm.drones.0.settings.trajectory.points.1.2", [[0, 0, 1]] * 3),
        "lights-not-base64": set_in("swarm.drones.0.settings.lights.data", "!!!"),
        "lights-bad-opcode": set_in("swarm.drones.0.settings.lights.data", "/w=="),
        "min-distance-zero": set_in("settings.validation.minDistance", 0),
        "min-distance-negative": set_in("settings.validation.minDistance", -2),
        "velocity-negative": set_in("settings.validation.maxVelocityXY", -1),
        "velocity-text": set_in("settings.validation.maxVelocityXY", "fast"),
        "origin-200": set_in("environment.location.origin", [2_000_000_000, 0, 0]),
        "origin-text": set_in("environment.location.origin", "here"),
        "orientation-text": set_in("environment.location.orientation", "north"),
        "cue-time-text": set_in("settings.cues.items", [{"name": "go", "time": "soon"}]),
        "cues-not-list": set_in("settings.cues.items", 7),
        "ref-missing": set_in("swarm.drones.0.settings.trajectory", {"$ref": "./drones/nope.json#"}),
        "home-text": set_in("swarm.drones.0.settings.home", "pad 3"),
    }.items():
        c[f"skyc-{name}"] = Case(("import", "s.skyc", "-o", "o.dls"), "s.skyc", {"s.skyc": skyc(good, change)})
    for name, data in {
        "not-zip": b"not a zip at all",
        "no-show-json": _zip({"readme.txt": b"hi"}),
        "show-not-json": _zip({"show.json": b"{oops"}),
        "show-list": _zip({"show.json": b"[1, 2]"}),
        "ref-cycle": _zip({"show.json": b'{"$ref": "./a.json#"}', "a.json": b'{"$ref": "./a.json#"}'}),
        "bomb": bomb("show.json", "s.skyc"),
    }.items():
        c[f"skyc-{name}"] = Case(("import", "s.skyc", "-o", "o.dls"), "s.skyc", {"s.skyc": data})
    c["import-unknown-type"] = Case(("import", "notes.txt", "-o", "o.dls"), "notes.txt")
    c["import-missing"] = Case(("import", "nope.skyc", "-o", "o.dls"), "nope.skyc")

    # Skybrush CSV exports.
    for name, data in {
        "no-csv": _zip({"readme.txt": b"hi"}),
        "header": _zip({"Drone 1.csv": b"time,x,y,z\n0,0,0,0\n"}),
        "word": csv_zip("0,0,0,0,255,255,255", "500,zero,0,1,255,255,255"),
        "time-huge": csv_zip("0,0,0,0,255,255,255", "1000000000000000,0,0,1,255,255,255"),
        "time-backwards": csv_zip("500,0,0,0,255,255,255", "0,0,0,1,255,255,255"),
        "time-negative": csv_zip("-500,0,0,0,255,255,255", "0,0,0,1,255,255,255"),
        "nan": csv_zip("0,0,0,0,255,255,255", "500,nan,0,1,255,255,255"),
        "coordinate-huge": csv_zip("0,0,0,0,255,255,255", "500,1e300,0,1,255,255,255"),
        "colour-300": csv_zip("0,0,0,0,300,0,0", "500,0,0,1,255,255,255"),
        "colour-negative": csv_zip("0,0,0,0,-1,0,0", "500,0,0,1,255,255,255"),
        "binary": _zip({"Drone 1.csv": b"Time [msec],x\n\x00\x01\x02"}),
        "empty-member": _zip({"Drone 1.csv": b""}),
        "no-samples": csv_zip(""),
        "bomb": bomb("Drone 1.csv", "s.zip"),
    }.items():
        c[f"csv-{name}"] = Case(("import", "s.zip", "-o", "o.dls"), "s.zip", {"s.zip": data})

    # QGroundControl geofences.
    for name, data in {
        "not-json": b"{fence",
        "list": b"[]",
        "file-type": plan({"fileType": "Mission"}),
        "no-geofence": plan({"fileType": "Plan"}),
        "polygons-number": fence(good, lambda d: d["geoFence"].update(polygons=5)),
        "circles-text": fence(good, lambda d: d["geoFence"].update(circles="round")),
        "two-vertices": fence(good, lambda d: d["geoFence"]["polygons"][0].update(polygon=[[0, 0], [0, 1e-4]])),
        "vertex-text": fence(good, lambda d: d["geoFence"]["polygons"][0].update(polygon=[["a", "b"]] * 3)),
        "latitude-200": fence(good, lambda d: d["geoFence"]["polygons"][0].update(polygon=[[200, 0], [0, 1], [1, 1]])),
        "far-away": fence(good, lambda d: d["geoFence"]["polygons"][0].update(polygon=[[10, 10], [10, 11], [11, 11]])),
        "circle-radius-negative": fence(
            good,
            lambda d: d["geoFence"].update(
                polygons=[], circles=[{"circle": {"center": [47.397742, 8.545594], "radius": -5}, "inclusion": True}]
            ),
        ),
        "circle-radius-text": fence(
            good,
            lambda d: d["geoFence"].update(
                polygons=[], circles=[{"circle": {"center": [47.397742, 8.545594], "radius": "big"}}]
            ),
        ),
        "empty": fence(good, lambda d: d["geoFence"].update(polygons=[], circles=[])),
    }.items():
        c[f"plan-{name}"] = Case(
            ("import", "show.skyc", "--fence", "f.plan", "-o", "o.dls"), "f.plan", {"f.plan": data}
        )

    # Other commands' numbers and combinations.
    export = ("export", "show.dls", "--format", "skybrush-csv", "-o", "o.zip")
    for v in ["0", "nan", "20000", "inf", "-1"]:
        c[f"cmd-export-rate={v}"] = Case((*export, "--rate", v), "--rate")
    c["cmd-export-format"] = Case(("export", "show.dls", "--format", "kml", "-o", "o.kml"), "--format")
    for flag, v in [
        ("--drones", "30000"),
        ("--drones", "0"),
        ("--drones", "abc"),
        ("--base-port", "70000"),
        ("--bind-port", "-1"),
        ("--speed", "0"),
        ("--stream-scale", "nan"),
        ("--shard", "5/2"),
    ]:
        c[f"cmd-sim{flag}={v}"] = Case(("sim", flag, v), flag)
    c["cmd-sim-ports-overflow"] = Case(("sim", "--drones", "10", "--base-port", "65530"), "--base-port")
    c["cmd-sim-offline-missing"] = Case(("sim", "--offline", "nope.dls"), "nope.dls")
    c["cmd-sim-spares-without-show"] = Case(("sim", "--spares", "2"), "--spares")
    c["cmd-origin-latitude"] = Case(("import", "show.skyc", "-o", "o.dls", "--origin", "91,8,400"), "--origin")
    c["cmd-origin-text"] = Case(
        ("export", "show.dls", "--format", "skyc", "-o", "o.skyc", "--origin", "north"), "--origin"
    )
    c["cmd-fly-nowhere"] = Case(("fly", "show.dls"), "--sim")
    c["cmd-fly-urls"] = Case(("fly", "show.dls", "--connect", "udpin://0.0.0.0:14540"), "--connect")
    for flag, v in [
        ("--rate", "nan"),
        ("--rate", "0"),
        ("--rate", "1e9"),
        ("--workers", "0"),
        ("--event", "bogus"),
        ("--event", "pause@nan"),
        ("--event", "pause@99999"),
        ("--event", "land:9@1"),
    ]:
        c[f"cmd-fly{flag}={v}"] = Case(("fly", "show.dls", "--sim", flag, v), flag)
    c["cmd-fly-recover-sim"] = Case(("fly", "show.dls", "--sim", "--recover"), "--recover")
    c["cmd-fly-time-scale-real"] = Case(
        ("fly", "show.dls", "--connect", "udpin://0.0.0.0:14540", "--time-scale", "0.5"), "--time-scale"
    )
    c["cmd-fly-time-scale=2"] = Case(("fly", "show.dls", "--sim", "--time-scale", "2"), "--time-scale")
    c["cmd-fly-connect-range"] = Case(("fly", "show.dls", "--connect", "udpin://0.0.0.0:14549-14540"), "--connect")
    c["cmd-fly-connect-twice"] = Case(
        ("fly", "show.dls", "--connect", "udpin://0.0.0.0:14540-14560", "--connect", "udpin://0.0.0.0:14545"),
        "--connect",
    )
    c["cmd-fly-connect-full"] = Case(("fly", "show.dls", "--connect", "udpin://0.0.0.0:14540-14800"), "--connect")
    configs = {
        ("envelope", "--envelope", "e.toml"): {
            "negative": b"[envelope]\nz_vel_down_mps = -1\n",
            "unknown-key": b"[envelope]\nmax_speed = 3\n",
            "not-toml": b"[envelope\n",
        },
        ("lights", "--lights-config", "l.toml"): {
            "sets": b"[lights]\nsets = [1, 2]\n",
            "channel": b'[lights]\nchannel = "dmx"\n',
            "drone": b"[lights.drone.0]\n",
            "not-toml": b"[lights\n",
        },
    }
    for (kind, flag, file), texts in configs.items():
        for name, text in texts.items():
            c[f"cmd-fly-{kind}-{name}"] = Case(("fly", "show.dls", "--sim", flag, file), file, {file: text})
    c["cmd-fly-envelope-missing"] = Case(("fly", "show.dls", "--sim", "--envelope", "nope.toml"), "nope.toml")
    c["cmd-artwork-folder"] = Case(("artwork", "-o", "d"), "-o d", {"d": folder("d")})
    return c


# --- the test ----------------------------------------------------------------------------------------


def _snapshot(root: Path) -> dict[str, tuple]:
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(root))] = (st.st_mode, p.read_bytes() if p.is_file() and not p.is_symlink() else None)
    return out


def _vm_rss_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


GOOD = good_inputs()
CASES = cases(GOOD)


def test_the_corpus_covers_every_kind_of_input():
    kinds = {name.split("-")[0] for name in CASES}
    assert len(CASES) >= 150
    assert {"flag", "out", "spec", "dls", "skyc", "csv", "plan", "cmd", "points", "text"} <= kinds


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_refused_in_one_line(name, tmp_path):
    case = CASES[name]
    for file, content in GOOD.items():
        (tmp_path / file).write_bytes(content)
    for file, content in case.files.items():
        if callable(content):
            content(tmp_path)
        else:
            (tmp_path / file).write_bytes(content)
    before = _snapshot(tmp_path)
    rss = _vm_rss_bytes()

    result = run_dls(list(case.argv), tmp_path)

    lines = result.err.strip().splitlines()
    assert result.code == 2, (result.code, result.err[-2000:])
    assert len(lines) == 1 and "Traceback" not in result.err, result.err[-2000:]
    assert lines[0].startswith("dls"), lines[0]
    assert case.expect in lines[0], lines[0]
    assert result.seconds < 10.0
    assert result.peak_rss_bytes - rss < 2**30
    assert _snapshot(tmp_path) == before, "a refused command wrote or changed a file"
