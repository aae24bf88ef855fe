"""The PX4 parameters a show needs, from its own limits, so that nothing is left for PX4 to clamp.

PX4 bounds an offboard velocity setpoint (feed-forward plus its position correction) by
MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP and MPC_Z_VEL_MAX_DN (default 1.5 m/s down: a show planned at
2.5 m/s descended at 1.45 m/s on PX4 SITL), and ramps a takeoff over MPC_TKO_RAMP_T (3 s: drones
left the ground up to 2.8 s late). MPC_ACC_* and MPC_JERK_MAX shape PX4's own modes (Hold, Land,
the failsafes a show can fall into), so they are set to at least the show's too. A requirement
is met by the value a drone has, or set within the operator's ``Envelope``, or refused.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.limits import Limits

#: PX4's defaults for the offboard velocity bounds: horizontal, up, down (m/s). The simulator's
#: vehicles start with them; a drone prepared for a show keeps them where the show needs less.
PX4_VELOCITY_DEFAULTS = {"MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5}
#: Velocity headroom above the planned speed for PX4's position correction on top of the
#: feed-forward (its P gain 0.95/s on a 0.3 m error is 0.3 m/s).
VELOCITY_HEADROOM_MPS = 1.0
#: Acceleration and jerk headroom, as a factor.
HEADROOM = 1.25


@dataclass(frozen=True)
class Envelope:
    """The most a fleet's operator lets dls set on their drones (a show needing more is refused)."""

    xy_vel_mps: float = 20.0
    z_vel_up_mps: float = 8.0
    z_vel_down_mps: float = 4.0
    acc_mps2: float = 10.0
    jerk_mps3: float = 40.0
    #: How well the operator vouches the drones know their positions (m), instead of what their
    #: GPS reports; 0: what they report. For simulators that report worse than they fly (PX4
    #: SITL's GPS says 0.9 m and 1.78 m and wanders a few decimetres).
    position_error_m: float = 0.0
    #: The drones' linear air drag per kilogram (1/s; force = -drag x mass x velocity). PX4 does
    #: not feed it forward: its velocity loop's integrator learns it over seconds, and a climb at
    #: 2 m/s lagged its plan by 0.6 m on PX4 SITL (SIH: SIH_KDV / SIH_MASS = 1.0). dls adds
    #: drag x planned velocity to each acceleration setpoint; 0: none.
    drag_per_s: float = 0.0


def load_envelope(text: str, source: str) -> Envelope:
    """An ``[envelope]`` table (configs/envelope.toml), every bound positive and finite."""
    from dataclasses import fields

    from planner.fields import Fields, read_toml

    table = Fields(source, "envelope", read_toml(text, source).get("envelope", {}))
    base = Envelope()
    values = {
        f.name: table.number(
            f.name,
            getattr(base, f.name),
            positive=f.name not in ("position_error_m", "drag_per_s"),
            minimum=0.0,
            maximum=100.0,
        )
        for f in fields(Envelope)
    }
    table.done()
    return Envelope(**values)


@dataclass(frozen=True)
class Requirement:
    """``name`` must be at least (or, with ``at_most``, at most) ``value``; ``allowed`` bounds what
    dls may set; ``why`` is the show's limit it comes from (a spec key), ``why_value`` its value."""

    name: str
    value: float
    allowed: float
    why: str
    why_value: float | None = None
    at_most: bool = False

    def met_by(self, current: float) -> bool:
        return current <= self.value + 1e-6 if self.at_most else current >= self.value - 1e-6

    def problem(self) -> str | None:
        """Why dls may not set it (the fix included), or None."""
        if self.at_most or self.value <= self.allowed + 1e-9:
            return None
        return (
            f"{self.name} must be at least {self.value:g} for {self.why} {self.why_value:g}, above the "
            f"{self.allowed:g} the fleet allows; lower {self.why} in the show or raise the fleet's envelope"
        )


def requirements(limits: Limits, envelope: Envelope = Envelope()) -> list[Requirement]:
    v_xy, v_z = limits.v_xy_mps + VELOCITY_HEADROOM_MPS, limits.v_z_mps + VELOCITY_HEADROOM_MPS / 2
    a, j = limits.a_mps2 * HEADROOM, limits.j_mps3 * HEADROOM
    vz, acc = ("limits.v_z_mps", limits.v_z_mps), ("limits.a_mps2", limits.a_mps2)
    return [
        Requirement("MPC_XY_VEL_MAX", v_xy, envelope.xy_vel_mps, "limits.v_xy_mps", limits.v_xy_mps),
        Requirement("MPC_Z_VEL_MAX_UP", v_z, envelope.z_vel_up_mps, *vz),
        Requirement("MPC_Z_VEL_MAX_DN", v_z, envelope.z_vel_down_mps, *vz),
        Requirement("MPC_ACC_HOR", a, envelope.acc_mps2, *acc),
        Requirement("MPC_ACC_UP_MAX", a, envelope.acc_mps2, *acc),
        Requirement("MPC_ACC_DOWN_MAX", a, envelope.acc_mps2, *acc),
        Requirement("MPC_JERK_MAX", j, envelope.jerk_mps3, "limits.j_mps3", limits.j_mps3),
        # The show's takeoff is already a jerk-limited climb from rest; PX4's ramp on top of it
        # only delays the liftoff.
        Requirement("MPC_TKO_RAMP_T", 0.0, 0.0, "the show's own takeoff profile", at_most=True),
    ]


def flown_velocity_limits(limits: Limits) -> tuple[float, float, float]:
    """Horizontal, up, down velocity bounds of a drone prepared for this show (PX4's defaults where
    the show needs less): what the offline simulation flies with."""
    need = {r.name: r.value for r in requirements(limits)}
    return tuple(max(default, need[name]) for name, default in PX4_VELOCITY_DEFAULTS.items())
