"""Run ``dls`` as its own process, cheaply: fork this one (planner already imported), so each
bad-input case gets a real exit code, real stderr (tracebacks included), a wall-clock limit and a
memory measurement, in milliseconds instead of a fresh interpreter's seconds."""

from __future__ import annotations

import os
import resource
import signal
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Outcome:
    code: int | None  # None: killed at the time limit
    out: str
    err: str
    seconds: float
    peak_rss_bytes: int


def _vm_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0


def run_dls(argv: list[str], cwd: Path, timeout_s: float = 10.0, memory_bytes: int = 2**30) -> Outcome:
    out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    ceiling = _vm_bytes() + 2 * memory_bytes  # a blow-up fails fast instead of swapping the machine
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:  # the child: behave as the dls console script would
        code = 1
        try:
            os.chdir(cwd)
            os.dup2(out.fileno(), 1)
            os.dup2(err.fileno(), 2)
            sys.stdout = open(1, "w", closefd=False)
            sys.stderr = open(2, "w", closefd=False)
            resource.setrlimit(resource.RLIMIT_AS, (ceiling, ceiling))
            from gcs.cli import main

            code = main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            traceback.print_exc()
            code = 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code if isinstance(code, int) else 1)
    code, usage = None, None
    while time.monotonic() - t0 < timeout_s:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            code = os.waitstatus_to_exitcode(status)
            break
        time.sleep(0.005)
    else:
        os.kill(pid, signal.SIGKILL)
        _, _, usage = os.wait4(pid, 0)
    seconds = time.monotonic() - t0
    out.seek(0), err.seek(0)
    return Outcome(code, out.read(), err.read(), seconds, usage.ru_maxrss * 1024)
