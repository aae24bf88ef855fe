"""Where the show frame sits on Earth.

The show frame is metres: x to the right as the audience sees it, y away from the audience, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Where a show may be: on Earth, at a plausible altitude (m AMSL), any heading (degrees).
RANGES: dict[str, tuple[float, float]] = {
    "origin_lat_deg": (-90.0, 90.0),
    "origin_lon_deg": (-180.0, 180.0),
    "origin_alt_m": (-500.0, 9000.0),
    "heading_deg": (-360.0, 360.0),
}


@dataclass(frozen=True)
class Frame:
    """Where the show frame sits on Earth; +y (away from the audience) points at ``heading_deg``.

    The default origin is PX4 SITL's default home, so a show planned without a ``[frame]`` flies on
    PX4 SITL and on our simulator as it is."""

    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    heading_deg: float = 0.0

    @property
    def origin(self) -> tuple[float, float, float]:
        """Latitude and longitude in degrees, altitude in metres (AMSL)."""
        return self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m
