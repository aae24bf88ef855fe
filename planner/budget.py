"""What one command may cost: the documented ceilings every input is checked against before the
work starts, so that no file or number can make dls hang or fill the memory."""

from __future__ import annotations

from planner.errors import InputError

#: The field's record is about 16,000 drones; planning that takes seconds, more is refused.
MAX_DRONES = 20_000
#: Longer than any light show; a longer plan is a mistake in the times or limits.
MAX_SHOW_S = 3600.0
#: The smallest separation limit a show may have (its certificate samples at this scale).
MIN_SEPARATION_M = 0.1
#: Formations: the largest extent, and how far from the origin anything may be placed.
MAX_SIZE_M = 2000.0
MAX_COORD_M = 5000.0
#: ZIP archives (.dls, .skyc, Skybrush CSV) are read only up to these decompressed sizes.
MAX_MEMBER_BYTES = 64 * 2**20
MAX_ARCHIVE_BYTES = 1024 * 2**20
MAX_ARCHIVE_MEMBERS = MAX_DRONES + 100
#: Drones x polynomial pieces of an imported show (the padded arrays take 100 bytes each).
MAX_PIECES = 5_000_000
#: LED keyframes: per drone, and shared timeline x drones of an imported show.
MAX_LIGHT_KEYS = 100_000
MAX_LIGHT_CELLS = 50_000_000
#: Skybrush CSV export: samples per second, and drones x samples in all.
MAX_EXPORT_RATE_HZ = 100.0
MAX_EXPORT_ROWS = 10_000_000


def check_drones(n: int, where: str, fix: str = "") -> None:
    if n > MAX_DRONES:
        raise InputError(
            f"{where}: {n} drones is more than dls plans ({MAX_DRONES}); {fix or f'give at most {MAX_DRONES}'}"
        )


def check_duration(duration_s: float, where: str, fix: str) -> None:
    if not duration_s <= MAX_SHOW_S:
        hours = duration_s / 3600
        raise InputError(
            f"{where}: makes a show of {hours:.3g} hours, longer than the {MAX_SHOW_S / 3600:g} hour limit; {fix}"
        )
