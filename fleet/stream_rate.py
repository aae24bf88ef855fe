"""The setpoint stream's rate as measured, and the refusal to take off on a machine that cannot keep it.

A GCS too slow for its fleet does not show it in its own figures first: its ticks simply come
later, every drone gets fewer setpoints and tracks worse, and at a quarter of the rate PX4
leaves offboard. Before takeoff the stream already runs (the drones hold their first setpoint
while they spool up), so its rate is measured there, on the real load, and the show does not
start when it falls short.
"""

from __future__ import annotations

from collections import deque

from planner.errors import InputError

#: The share of the asked rate the stream must reach before takeoff (a show's ticks carry lights
#: and checks as well).
RATE_FLOOR = 0.8
#: Show seconds of ticks the rate is measured over.
RATE_WINDOW_S = 1.5


class StreamTooSlow(InputError):
    """The machine cannot stream the fleet's setpoints at the asked rate; nothing took off."""


class TickRate:
    """The streaming loop's ticks (show seconds), for the rate each drone gets."""

    def __init__(self, rate_hz: float) -> None:
        self.times: deque[float] = deque(maxlen=int(rate_hz * RATE_WINDOW_S * 2) + 2)

    def tick(self, now: float) -> None:
        self.times.append(now)

    def rate_hz(self, now: float) -> float:
        """Ticks a second over the last RATE_WINDOW_S before ``now`` (NaN if the stream is younger)."""
        if not self.times or self.times[0] > now - RATE_WINDOW_S:
            return float("nan")
        return sum(now - RATE_WINDOW_S <= t < now for t in self.times) / RATE_WINDOW_S


def check_rate(measured_hz: float, rate_hz: float, drones: int) -> None:
    """Refuse the start when the measured rate is short of RATE_FLOOR of the asked one."""
    if measured_hz >= RATE_FLOOR * rate_hz or measured_hz != measured_hz:  # (NaN: not measured)
        return
    raise StreamTooSlow(
        f"the GCS streamed {measured_hz:.1f} setpoints a second to each of its {drones} drones before "
        f"takeoff, of the {rate_hz:g} asked (--rate): this machine is too slow for them, so nothing took off; "
        "fly with more --workers, a lower --rate (PX4 needs more than 2) or, with --sim, a lower --time-scale"
    )
