"""The report ``dls check`` prints: separation certificate, limits maxima and the violations.

Drones are numbered from 1, as in the exported files (``drone_0001``, ``Drone 1.csv``)."""

from __future__ import annotations

from planner.geofence import fence_violations, margin_violations
from planner.show import Show

#: Separation violations listed one by one (all are counted).
MAX_LISTED = 100


def check_report(show: Show) -> dict:
    sep, kin = show.separation, show.kinematics
    limit = show.limits.min_separation_m
    violations = [
        {
            "kind": "separation",
            "drones": [int(v["i"]) + 1, int(v["j"]) + 1],
            "distance_m": round(float(v["distance_m"]), 4),
            "time_s": round(float(v["time_s"]), 3),
            "message": f"drones {int(v['i']) + 1} and {int(v['j']) + 1} come {float(v['distance_m']):.2f} m apart "
            f"at t = {float(v['time_s']):.2f} s, closer than {limit:g} m",
        }
        for v in sep.violations[:MAX_LISTED]
    ]
    violations += [{"kind": "limit", "message": m} for m in kin.violations(show.limits)]
    if show.geofence is not None:
        outside = fence_violations(show.trajectory, show.geofence)
        violations += [{"kind": "geofence", "message": m} for m in outside]
        if not outside:
            margin = margin_violations(show.trajectory, show.geofence, show.limits)
            violations += [{"kind": "geofence_margin", "message": m} for m in margin]
    return {
        "name": show.name,
        "drones": show.drones,
        "duration_s": round(show.duration_s, 3),
        "min_separation_m": round(sep.min_distance_m, 4),
        "min_separation_pair": [int(k) + 1 for k in sep.pair],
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
        "violation_count": int(len(sep.violations)) + len(violations) - min(len(sep.violations), MAX_LISTED),
        "violations": violations,
        "repaired": list(show.repaired),
    }
