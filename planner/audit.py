"""The report ``dls check`` prints: separation certificate, limits maxima and every violation."""

from __future__ import annotations

from planner.geofence import fence_violations
from planner.show import Show


def check_report(show: Show) -> dict:
    sep, kin = show.separation, show.kinematics
    violations = [
        {
            "kind": "separation",
            "drones": [int(v["i"]), int(v["j"])],
            "distance_m": round(float(v["distance_m"]), 4),
            "time_s": round(float(v["time_s"]), 3),
        }
        for v in sep.violations[:100]
    ]
    violations += [{"kind": "limit", "message": m} for m in kin.violations(show.limits)]
    if show.geofence is not None:
        violations += [{"kind": "geofence", "message": m} for m in fence_violations(show.trajectory, show.geofence)]
    return {
        "name": show.name,
        "drones": show.drones,
        "duration_s": round(show.duration_s, 3),
        "min_separation_m": round(sep.min_distance_m, 4),
        "min_separation_pair": list(sep.pair),
        "min_separation_time_s": round(sep.time_s, 3),
        "separation_limit_m": show.limits.min_separation_m,
        "separation_method": "exact closest approach for synchronised straight lines; rigorous lower bound for per-drone polynomials",
        **{k: round(v, 4) for k, v in kin.maxima().items()},
        "limits": {
            "v_xy_mps": show.limits.v_xy_mps,
            "v_z_mps": show.limits.v_z_mps,
            "a_mps2": show.limits.a_mps2,
            "j_mps3": show.limits.j_mps3,
        },
        "separation_violations": int(len(sep.violations)),
        "violations": violations,
        "repaired": list(show.repaired),
    }
