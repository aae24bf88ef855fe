"""Show frame <-> latitude/longitude, for fences and file formats that speak geodetic.

Local tangent plane (equirectangular) approximation: errors are centimetres over the few hundred
metres a show spans. The show frame's +y points at ``heading_deg`` (clockwise from north); +x is
90 degrees to its right.
"""

from __future__ import annotations

import numpy as np

EARTH_RADIUS_M = 6_378_137.0


def local_to_latlon(xy_m: np.ndarray, origin_lat_deg: float, origin_lon_deg: float, heading_deg: float) -> np.ndarray:
    h = np.radians(heading_deg)
    x, y = xy_m[:, 0], xy_m[:, 1]
    east = x * np.cos(h) + y * np.sin(h)
    north = -x * np.sin(h) + y * np.cos(h)
    lat = origin_lat_deg + np.degrees(north / EARTH_RADIUS_M)
    lon = origin_lon_deg + np.degrees(east / (EARTH_RADIUS_M * np.cos(np.radians(origin_lat_deg))))
    return np.column_stack([lat, lon])


def latlon_to_local(
    latlon_deg: np.ndarray, origin_lat_deg: float, origin_lon_deg: float, heading_deg: float
) -> np.ndarray:
    h = np.radians(heading_deg)
    north = np.radians(latlon_deg[:, 0] - origin_lat_deg) * EARTH_RADIUS_M
    east = np.radians(latlon_deg[:, 1] - origin_lon_deg) * EARTH_RADIUS_M * np.cos(np.radians(origin_lat_deg))
    x = east * np.cos(h) - north * np.sin(h)
    y = east * np.sin(h) + north * np.cos(h)
    return np.column_stack([x, y])
