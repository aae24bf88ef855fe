"""QGroundControl plan files (``.plan``): the geofence part, to and from the show frame."""

from __future__ import annotations

import json

import numpy as np

from planner.errors import InputError
from planner.fields import is_number
from planner.frame import Frame
from planner.geodesy import latlon_to_local, local_to_latlon
from planner.geofence import Geofence

#: A fence is a few shapes of tens of vertices; past these a file is not a fence someone drew.
MAX_FENCE_AREAS = 100
MAX_FENCE_VERTICES = 10_000


def write_plan(fence: Geofence, frame: Frame) -> bytes:
    polygons = [
        {
            "polygon": [
                [round(lat, 8), round(lon, 8)]
                for lat, lon in local_to_latlon(poly, frame.origin_lat_deg, frame.origin_lon_deg, frame.heading_deg)
            ],
            "inclusion": bool(inc),
            "version": 1,
        }
        for poly, inc in zip(fence.polygons, fence.inclusion)
    ]
    plan = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "dls",
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "vehicleType": 2,
            "cruiseSpeed": 5,
            "hoverSpeed": 5,
            "items": [],
            "plannedHomePosition": list(frame.origin),
        },
        "geoFence": {"version": 2, "circles": [], "polygons": polygons},
        "rallyPoints": {"version": 2, "points": []},
    }
    return json.dumps(plan, indent=2).encode()


def read_plan(data: bytes, source: str, frame: Frame, max_altitude_m: float) -> Geofence:
    """Polygons and circles of a plan's geoFence, in the show frame of ``frame``."""
    try:
        plan = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(f"{source}: not valid JSON; a QGroundControl .plan file is JSON") from None
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise InputError(f'{source}: fileType is not "Plan"; give a QGroundControl plan file')
    fence = plan.get("geoFence")
    if not isinstance(fence, dict):
        raise InputError(f"{source}: geoFence is missing; draw a fence in QGroundControl and save the plan")
    polygons, inclusion = [], []
    for key in ("polygons", "circles"):
        if not isinstance(fence.get(key, []), list):
            raise InputError(f"{source}: geoFence.{key} must be a list; save the plan again in QGroundControl")
    if len(fence.get("polygons", [])) + len(fence.get("circles", [])) > MAX_FENCE_AREAS:
        raise InputError(f"{source}: geoFence has more than {MAX_FENCE_AREAS} polygons and circles; simplify it")
    for k, item in enumerate(fence.get("polygons", [])):
        try:
            latlon = np.asarray(item["polygon"], dtype=float).reshape(-1, 2)
        except (KeyError, TypeError, ValueError, IndexError):
            raise InputError(f"{source}: geoFence.polygons[{k}].polygon must be a list of [lat, lon]") from None
        if len(latlon) < 3 or not np.isfinite(latlon).all():
            raise InputError(f"{source}: geoFence.polygons[{k}] needs at least 3 finite vertices")
        if len(latlon) > MAX_FENCE_VERTICES:
            raise InputError(
                f"{source}: geoFence.polygons[{k}] has {len(latlon)} vertices, more than the {MAX_FENCE_VERTICES} "
                "dls reads; simplify it in QGroundControl"
            )
        _on_earth(latlon, f"{source}: geoFence.polygons[{k}]", frame)
        polygons.append(latlon_to_local(latlon, frame.origin_lat_deg, frame.origin_lon_deg, frame.heading_deg))
        inclusion.append(item.get("inclusion", True) is not False)
    for k, item in enumerate(fence.get("circles", [])):
        try:
            centre = np.asarray(item["circle"]["center"], dtype=float).reshape(1, 2)
            radius = item["circle"]["radius"]
            if not is_number(radius) or not 0 < radius <= 10_000 or not np.isfinite(centre).all():
                raise ValueError
        except (KeyError, TypeError, ValueError, IndexError):
            raise InputError(
                f"{source}: geoFence.circles[{k}] must have circle.center [lat, lon] and circle.radius (0 to 10000 m)"
            ) from None
        _on_earth(centre, f"{source}: geoFence.circles[{k}]", frame)
        c = latlon_to_local(centre, frame.origin_lat_deg, frame.origin_lon_deg, frame.heading_deg)[0]
        a = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        # The inscribed 64-gon, so staying inside it means staying inside the circle.
        polygons.append(c + radius * np.column_stack([np.cos(a), np.sin(a)]))
        inclusion.append(item.get("inclusion", True) is not False)
    if not polygons:
        raise InputError(f"{source}: the geofence has no polygon or circle; draw one in QGroundControl")
    return Geofence(tuple(polygons), tuple(inclusion), max_altitude_m)


def _on_earth(latlon: np.ndarray, where: str, frame: Frame) -> None:
    """Vertices must be real places, and near the show (the local frame is a tangent plane)."""
    if np.any(np.abs(latlon[:, 0]) > 90) or np.any(np.abs(latlon[:, 1]) > 180):
        raise InputError(f"{where}: a vertex is not on Earth; give [latitude, longitude] in degrees")
    local = latlon_to_local(latlon, frame.origin_lat_deg, frame.origin_lon_deg, frame.heading_deg)
    if np.abs(local).max() > 20_000:
        raise InputError(f"{where}: lies more than 20 km from the show's origin; draw the fence around the show")
