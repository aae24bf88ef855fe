"""Our light programs against Skybrush's own player (libskybrush, built from a checkout here).

    .venv/bin/python bench/libskybrush_lights.py --libskybrush PATH [SHOW ...]

Builds libskybrush (cmake, a C compiler) and a small player on it, then plays every drone's light
program, as a .skyc file carries it, at 50 Hz and compares with what dls evaluates: the real
20-drone demo as imported, the demo written again, and each named show from configs/shows as
exported. Instants are 1 ms after each frame: libskybrush runs one bytecode command per step, so
at a step's exact millisecond it still shows the colour before the step.
Not part of CI (it needs the libskybrush sources: the search tool's fetch brings them).
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from planner import skybrush
from planner.show import plan_show
from planner.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT.parent / "shared" / "data" / "skybrush" / "demo-20-drones.skyc"
PLAYER_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include <skybrush/lights.h>
/* play FILE END_MS STEP_MS OFFSET_MS: a raw light program's colour at each step */
int main(int argc, char** argv) {
    static uint8_t buf[1 << 22];
    FILE* f = fopen(argv[1], "rb");
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    sb_light_program_t prog;
    sb_light_player_t player;
    if (sb_light_program_init(&prog) || sb_light_program_update_from_bytes(&prog, buf, n)) return 2;
    if (sb_light_player_init(&player, &prog)) return 3;
    unsigned long end = strtoul(argv[2], 0, 10), step = strtoul(argv[3], 0, 10), t = strtoul(argv[4], 0, 10);
    for (; t <= end; t += step) {
        sb_rgb_color_t c = sb_light_player_get_color_at(&player, t);
        printf("%d %d %d\n", c.red, c.green, c.blue);
    }
    return 0;
}
"""


def build(source: Path, work: Path) -> Path:
    subprocess.run(
        ["cmake", "-S", source, "-B", work / "build", "-DCMAKE_BUILD_TYPE=Release"], check=True, capture_output=True
    )
    subprocess.run(["cmake", "--build", work / "build", "--target", "skybrush", "-j2"], check=True, capture_output=True)
    (work / "play.c").write_text(PLAYER_C)
    exe = work / "play"
    subprocess.run(
        ["cc", "-O2", f"-I{source / 'include'}", f"-I{work / 'build' / 'include'}", work / "play.c",
         work / "build" / "src" / "libskybrush.a", "-lstdc++", "-lm", "-o", exe],
        check=True,
    )  # fmt: skip
    return exe


def programs_of(data: bytes) -> list[bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        doc = json.loads(z.read("show.json"))
    return [base64.b64decode(d["settings"]["lights"]["data"]) for d in doc["swarm"]["drones"]]


def worst(exe: Path, show, programs: list[bytes]) -> int:
    end = int(show.duration_s * 1000) // 20 * 20
    ts = np.arange(1, end + 1, 20)
    ours = np.stack([show.lights.evaluate(t / 1000) for t in ts]).astype(int)
    out = 0
    with tempfile.NamedTemporaryFile() as f:
        for d, program in enumerate(programs):
            f.seek(0), f.truncate(), f.write(program), f.flush()
            text = subprocess.run([exe, f.name, str(end), "20", "1"], capture_output=True, text=True, check=True).stdout
            theirs = np.array([line.split() for line in text.splitlines()], dtype=int)
            out = max(out, int(np.abs(theirs - ours[:, d]).max()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--libskybrush", type=Path, required=True, help="a libskybrush source tree")
    ap.add_argument("shows", nargs="*", default=["numbers", "letters", "butterfly"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        exe = build(args.libskybrush.resolve(), Path(tmp))
        demo_bytes = DEMO.read_bytes()
        demo = skybrush.read_skyc(demo_bytes, DEMO.name)
        with zipfile.ZipFile(io.BytesIO(demo_bytes)) as z:
            original = [
                base64.b64decode(json.loads(z.read(f"drones/drone_{d + 1:02d}/lights.json"))["data"]) for d in range(20)
            ]
        again = skybrush.write_skyc(demo)
        rows = [
            ("demo, its own programs", demo, original),
            ("demo written again", skybrush.read_skyc(again, "again.skyc"), programs_of(again)),
        ]
        for name in args.shows:
            show = plan_show(load_spec(ROOT / "configs" / "shows" / f"{name}.toml"))
            rows.append((f"{name} exported", show, programs_of(skybrush.write_skyc(show))))
        print("| show | drones | largest colour difference vs libskybrush at 50 Hz |")
        print("|---|---:|---:|")
        for label, show, programs in rows:
            print(f"| {label} | {show.drones} | {worst(exe, show, programs)}/255 |")


if __name__ == "__main__":
    main()
