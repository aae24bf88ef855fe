"""How well each drone knows where it is, and what that leaves its bubble.

The certificate holds planned positions apart; a drone flies its *estimate* to its setpoint, and
the GCS sees only that estimate. A drone whose true position may be ``u`` m off its estimate can
be ``u`` m further from its plan than its telemetry says, so its bubble (fleet/bubbles.py) is
judged on tracking error plus ``u``. PX4 reports its receiver's accuracy (GPS_RAW_INT h_acc,
v_acc); RTK fixed is a few centimetres, a plain 3D fix a metre or more, which leaves a show's
bubble no room: such a drone is refused at preflight, and one that loses RTK in flight leaves its
bubble and is taken out.
"""

from __future__ import annotations

import math

#: MAVSDK's fix types by number (telemetry.FixType) as the operator reads them.
FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float", 6: "RTK fixed"}
#: What a fix is taken to be worth when PX4 reports no accuracy (h_acc, v_acc of 0), in metres.
UNREPORTED_ACCURACY_M = {6: 0.05, 5: 0.5, 4: 1.0}
UNREPORTED_OTHERWISE_M = 2.5
#: The least of a bubble a drone must keep for tracking its plan (m): this simulator tracks shows
#: within 0.1-0.2 m RMS, PX4 SITL within 0.4-0.5 m.
MIN_TRACKING_ROOM_M = 0.25


def uncertainty_m(fix_type: int, h_acc_m: float, v_acc_m: float) -> float:
    """How far the drone's true position may be from its estimate: the worse of PX4's reported
    horizontal and vertical accuracy, or the fix's usual worth when none is reported."""
    if h_acc_m > 0 and v_acc_m > 0 and math.isfinite(h_acc_m + v_acc_m):
        return max(h_acc_m, v_acc_m)
    return UNREPORTED_ACCURACY_M.get(fix_type, UNREPORTED_OTHERWISE_M)


def position_problem(fix: str, uncertain_m: float, bubble_m: float, clearance_m: float) -> str:
    """Why a drone known to ``uncertain_m`` cannot fly in a ``bubble_m`` bubble ("" when it can);
    ``clearance_m`` is the distance two bodies must keep, for the certified distance it would need."""
    room = bubble_m - uncertain_m
    if bubble_m <= 0 or room >= MIN_TRACKING_ROOM_M:
        return ""
    needed = 2 * (uncertain_m + MIN_TRACKING_ROOM_M) + clearance_m
    return (
        f"its position is known to {uncertain_m:.2f} m ({fix}), which leaves {max(room, 0.0):.2f} m of its "
        f"{bubble_m:.2f} m bubble to fly in (at least {MIN_TRACKING_ROOM_M:.2f} m needed); fly it on RTK, plan a "
        f"show certified {needed:.1f} m apart, or state the fleet's accuracy (envelope position_error_m) for a "
        "simulator that reports worse than it flies"
    )
