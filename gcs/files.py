"""Writing outputs safely: all or nothing, never over anything but a regular file, never over one
of the command's own inputs, with the permissions the user's umask gives."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from planner.errors import InputError

_KINDS = {stat.S_IFDIR: "a folder", stat.S_IFCHR: "a device", stat.S_IFBLK: "a device", stat.S_IFIFO: "a pipe (FIFO)"}


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _kind(mode: int) -> str:
    return _KINDS.get(stat.S_IFMT(mode), "not a regular file")


def check_output(target: Path, flag: str, inputs: Iterable[Path | None] = ()) -> Path:
    """The file that writing ``target`` will replace (symlinks followed), refused with a one-line
    error if it is not a regular file, is one of ``inputs`` or cannot be made in its folder."""
    target = Path(target)
    real = Path(os.path.realpath(target))
    try:
        st = os.stat(real)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"{flag} {target}: cannot be written ({exc.strerror}); choose another path") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise InputError(f"{flag} {target}: is {_kind(st.st_mode)}; give the path of a file to write")
    for source in inputs:
        if source is None or st is None:
            continue
        try:
            other = os.stat(source)
        except OSError:
            continue
        if (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino):
            raise InputError(f"{flag} {target}: is the input {source} itself; write the output to another file")
    _can_make(real.parent, flag, target)
    return real


def check_distinct(outputs: dict[str, Path | None]) -> None:
    """Two outputs of one command must not be the same file."""
    seen: dict[str, str] = {}
    for flag, path in outputs.items():
        if path is None:
            continue
        key = os.path.realpath(path)
        if key in seen:
            raise InputError(f"{flag} {path}: is also given as {seen[key]}; give each output its own file")
        seen[key] = flag


@contextmanager
def atomic_path(target: Path, flag: str = "-o", inputs: Iterable[Path | None] = ()) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; it replaces ``target`` only if the block succeeds."""
    inputs = tuple(inputs)
    real = check_output(target, flag, inputs)
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", suffix=real.suffix, dir=real.parent)
    except OSError as exc:
        raise InputError(f"{flag} {target}: cannot be written ({exc.strerror}); choose another path") from None
    os.close(fd)
    try:
        yield Path(tmp)
        real = check_output(target, flag, inputs)  # nothing may have taken its place meanwhile
        try:
            mode = stat.S_IMODE(os.stat(real).st_mode)
        except FileNotFoundError:
            mode = 0o666 & ~_umask()
        os.chmod(tmp, mode)
        os.replace(tmp, real)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def check_folder(folder: Path, flag: str) -> Path:
    """A folder outputs can go into: it exists as a folder or can be made (no file in its way)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{flag} {folder}: is a file, not a folder; give a folder for the outputs")
    _can_make(folder, flag, folder)
    return folder


def _can_make(folder: Path, flag: str, named: Path) -> None:
    """``folder`` exists, or its nearest existing ancestor is a writable folder that can hold it."""
    for path in (folder, *folder.parents):
        if path.exists():
            if not path.is_dir():
                raise InputError(f"{flag} {named}: {path} is a file, not a folder; choose another path")
            if not os.access(path, os.W_OK | os.X_OK):
                raise InputError(f"{flag} {named}: {path} is not writable; choose another path")
            return
