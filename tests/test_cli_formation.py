"""`dls formation`: outputs a user can open, and one-line refusals that write nothing."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT


def test_formation_writes_points_and_preview(run_cli, tmp_path):
    out, png = tmp_path / "hello.csv", tmp_path / "hello.png"
    code, stdout, _ = run_cli(
        "formation", "text", "HELLO", "--count", "60", "--size", "60", "-o", out, "--preview", png
    )
    assert code == 0
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (60, 6)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "60 drones" in stdout
    # The CSV it writes is a point file it can read back.
    code, _, _ = run_cli("formation", "points", out, "-o", tmp_path / "again.csv")
    assert code == 0
    assert np.allclose(np.loadtxt(tmp_path / "again.csv", delimiter=",", skiprows=1), data)


def _bad_inputs(tmp):
    (tmp / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really a picture")
    (tmp / "corrupt.stl").write_bytes(b"solid x\nfacet normal nonsense\n")
    (tmp / "nan.csv").write_text("x,y,z\n0,0,10\n1,nan,10\n")
    (tmp / "inf.csv").write_text("0,0,10\n5,0,inf\n")
    (tmp / "close.csv").write_text("0,0,10\n0.5,0,10\n9,0,10\n")
    (tmp / "ragged.csv").write_text("0,0,10\n0,0\n")
    return {
        "missing picture": (["picture", tmp / "nope.png", "-n", "10"], "not found"),
        "corrupt picture": (["picture", tmp / "corrupt.png", "-n", "10"], "not a readable picture"),
        "corrupt mesh": (["mesh", tmp / "corrupt.stl", "-n", "10"], "corrupt.stl"),
        "empty text": (["text", "   ", "-n", "10"], "text is empty"),
        "unknown font family": (["text", "HI", "-n", "10", "--font", "No Such Font Family"], "no such font"),
        "missing font file": (["text", "HI", "-n", "10", "--font", tmp / "missing.ttf"], "missing.ttf"),
        "does not fit": (["text", "HELLO", "-n", "300", "--size", "10"], "--size "),
        "nan in points": (["points", tmp / "nan.csv"], "line 3"),
        "inf in points": (["points", tmp / "inf.csv"], "line 2"),
        "points too close": (["points", tmp / "close.csv"], "below the minimum spacing"),
        "ragged points": (["points", tmp / "ragged.csv"], "line 2"),
        "unknown shape": (["shape", "dodecagon", "-n", "10"], "unknown shape"),
        "unknown model": (["mesh", "spaceship", "-n", "10"], "spaceship"),
        "no count": (["shape", "star"], "count"),
    }


BAD_CASES = [
    "missing picture",
    "corrupt picture",
    "corrupt mesh",
    "empty text",
    "unknown font family",
    "missing font file",
    "does not fit",
    "nan in points",
    "inf in points",
    "points too close",
    "ragged points",
    "unknown shape",
    "unknown model",
    "no count",
]


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_one_line_exit_2_nothing_written(run_cli, tmp_path, case):
    argv, expect = _bad_inputs(tmp_path)[case]
    out, png = tmp_path / "out.csv", tmp_path / "out.png"
    code, stdout, stderr = run_cli("formation", *argv, "-o", out, "--preview", png)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dls: error: "), stderr
    assert expect in lines[0]
    assert "Traceback" not in stderr
    assert not out.exists() and not png.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]  # no temporary left behind


def test_console_script_exit_code_and_message(tmp_path):
    dls = ROOT / ".venv" / "bin" / "dls"
    cmd = [str(dls)] if dls.exists() else [sys.executable, "-m", "gcs.cli"]
    proc = subprocess.run(
        [*cmd, "formation", "text", "", "-n", "5", "-o", str(tmp_path / "x.csv")], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "text is empty" in proc.stderr
