"""ZIP archives read with size caps, so that a small file cannot expand to gigabytes (a zip bomb)."""

from __future__ import annotations

import io
import zipfile

from planner import budget
from planner.errors import InputError


class Archive:
    """The members of a ZIP held in memory; ``what`` says what the file should have been."""

    def __init__(self, data: bytes, source: str, what: str) -> None:
        self.source = source
        try:
            self.zip = zipfile.ZipFile(io.BytesIO(data))
            infos = self.zip.infolist()
        except (zipfile.BadZipFile, OSError, EOFError, ValueError):
            raise InputError(f"{source}: not a readable ZIP archive; give {what}") from None
        if len(infos) > budget.MAX_ARCHIVE_MEMBERS:
            raise InputError(
                f"{source}: holds {len(infos)} files, more than the {budget.MAX_ARCHIVE_MEMBERS} dls reads; give {what}"
            )
        total = sum(i.file_size for i in infos)
        big = max(infos, key=lambda i: i.file_size, default=None)
        if big is not None and big.file_size > budget.MAX_MEMBER_BYTES:
            raise InputError(
                f"{source}: member {big.filename} expands to {big.file_size / 2**20:.0f} MiB, more than the "
                f"{budget.MAX_MEMBER_BYTES // 2**20} MiB dls reads; give {what}"
            )
        if total > budget.MAX_ARCHIVE_BYTES:
            raise InputError(
                f"{source}: expands to {total / 2**20:.0f} MiB, more than the {budget.MAX_ARCHIVE_BYTES // 2**20} MiB "
                f"dls reads; give {what}"
            )
        self.names = {i.filename for i in infos}

    def fail(self, where: str, problem: str) -> InputError:
        return InputError(f"{self.source}: {where}: {problem}")

    def read(self, name: str) -> bytes:
        """One member's bytes (at most its declared size, which the caps above bound)."""
        try:
            return self.zip.read(name)
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError, RuntimeError) as exc:
            raise self.fail(
                name,
                f"cannot be unpacked ({type(exc).__name__}: CRC, encryption or compression); "
                "the file is damaged, write it again",
            ) from None
