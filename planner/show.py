"""A whole show: takeoff from the ground grid, formations with their holds, transitions, return
and landing, with the LED program, all certified. ``plan_show`` is the UATG pipeline end to end."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from planner import budget
from planner.errors import InputError
from planner.formation import Formation, make_formation
from planner.frame import Frame
from planner.geofence import Geofence, default_fence
from planner.ground import ground_grid
from planner.kinematics import LimitsReport, limits_report
from planner.light_motion import wave_keys
from planner.lights import LightBuilder, LightProgram
from planner.limits import Limits
from planner.motion import Motion, moving_hold
from planner.profiling import Stopwatch, timer
from planner.separation import SeparationReport, certify_stages, merge
from planner.spec import ShowSpec
from planner.trajectory import HoldStage, Trajectory
from planner.transition import line, plan_transition

PHASE_KINDS = ("takeoff", "transition", "hold", "return", "landing")
#: The takeoff climbs no faster than Skybrush's firmware assumes a takeoff does (2 m/s to 2.5 m),
#: so that a drone flying the show from a Skybrush file need not leave before the show starts.
TAKEOFF_SPEED_MPS = 2.0
#: Staging height for shows that say none (imported ones without a takeoff phase), as in [fleet].
DEFAULT_STAGING_LIFT_M = 6.0


@dataclass(frozen=True)
class Phase:
    name: str
    kind: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Show:
    name: str
    trajectory: Trajectory
    lights: LightProgram
    slots_m: np.ndarray  # (N, 3) ground slot each drone takes off from
    limits: Limits
    frame: Frame | None  # None: a show file that gave no place on Earth; flying it needs one
    phases: tuple[Phase, ...]
    separation: SeparationReport
    kinematics: LimitsReport
    repaired: tuple[str, ...] = ()
    geofence: Geofence | None = None
    #: What the show's source file held that dls does not use, written back when the show is
    #: exported to that format again (JSON values, keyed by format: {"skybrush": {...}}).
    source: dict | None = None

    @property
    def drones(self) -> int:
        return len(self.slots_m)

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s

    @property
    def landing_slots_m(self) -> np.ndarray:
        return self.trajectory.stages[-1].end_m

    @property
    def return_tau_s(self) -> float | None:
        """Show time the show's own way down (its return to the staging layer) begins; None for
        a plan without one (an imported show)."""
        return next((p.start_s for p in reversed(self.phases) if p.kind == "return"), None)

    @property
    def staging_lift_m(self) -> float:
        """Height of the staging layer above the ground slots: where the takeoff ends, where
        spares wait and where a way down (planner.descent) gathers the drones."""
        takeoff = next((p for p in self.phases if p.kind == "takeoff"), None)
        if takeoff is None:
            return DEFAULT_STAGING_LIFT_M
        return float(np.median(self.trajectory.evaluate(takeoff.end_s)[:, 2] - self.slots_m[:, 2]))


def _check_clear_of_staging(
    f: Formation, staging_alt: float, sep: float, name: str, motion: Motion | None = None
) -> None:
    low = motion.lowest_m(f.points_m) if motion is not None else float(f.points_m[:, 2].min())
    if low - staging_alt < 2 * sep:
        raise InputError(
            f"{name}: its lowest drone is at {low:.1f} m, too close to the staging layer at {staging_alt:g} m; "
            f"raise center_m so the formation starts above {staging_alt + 2 * sep:g} m"
        )


def _formation(spec: ShowSpec, index: int) -> Formation:
    try:
        return make_formation(spec.steps[index].formation, spec.base_dir)
    except InputError as exc:
        raise type(exc)(f"{spec.path}: formation[{index + 1}]: {exc}") from None


def plan_show(
    spec: ShowSpec,
    stopwatch: Stopwatch | None = None,
    progress: Callable[[str], None] | None = None,
    warn: Callable[[str], None] | None = None,
) -> Show:
    """``progress`` hears a short line after each step (a command line shows them on long plans),
    ``warn`` what the operator should know about a formation (an SVG shape left without drones)."""
    clock = timer(stopwatch)
    say = progress or (lambda line: None)
    n, limits, sep = spec.fleet.drones, spec.limits, spec.limits.min_separation_m
    holds = sum(step.hold_s for step in spec.steps)
    budget.check_duration(holds, f"{spec.path}: the hold_s of the formations", "shorten hold_s")
    with clock("formations"):
        formations = []
        for i in range(len(spec.steps)):
            formations.append(_formation(spec, i))
            say(f"formation {formations[-1].name}: {len(formations[-1])} points")
            for note in formations[-1].notes if warn else ():
                warn(note)
    slots = ground_grid(n, spec.fleet.grid_spacing_m, spec.fleet.grid_columns, spec.fleet.grid_center_m)
    lift = np.array([0.0, 0.0, spec.fleet.takeoff_altitude_m])
    staging = slots + lift
    for step, f in zip(spec.steps, formations):
        _check_clear_of_staging(f, spec.fleet.takeoff_altitude_m, sep, f"{spec.path}: {f.name}", step.motion)

    stages, phases, repaired, reports = [], [], [], []
    lights = LightBuilder(n)
    t = 0.0

    def add(stage_list, name: str, kind: str, report=None) -> tuple[float, float]:
        """Append stages; their certificate is ``report`` if the transition planner made one."""
        nonlocal t
        start = t
        with clock("certificate"):
            reports.append((report or certify_stages(stage_list, sep, limits.downwash_ratio), t, len(stages)))
        for st in stage_list:
            stages.append(st)
            t += st.duration_s
        phases.append(Phase(name, kind, start, t))
        return start, t

    with clock("trajectories"):
        takeoff = line("takeoff", slots, staging, replace(limits, v_z_mps=min(limits.v_z_mps, TAKEOFF_SPEED_MPS)))
    add([takeoff], "takeoff", "takeoff")
    pos, members = staging, np.zeros(n, dtype=bool)
    for index, (step, f) in enumerate(zip(spec.steps, formations)):
        plan = plan_transition(
            f"transition to {f.name}", pos, members, f.points_m, staging, limits, limits.downwash_ratio, stopwatch
        )
        start, end = add(plan.stages, f"to {f.name}", "transition", plan.report)
        say(f"transition to {f.name}: assigned and certified")
        if plan.repaired:
            repaired.append(f.name)
        colors = np.zeros((n, 3), dtype=np.uint8)
        flying = plan.assignment.flying
        colors[flying] = f.colors_rgb[plan.assignment.goal_of_drone[flying]]
        lights.key(start, lights.current)
        lights.key(end, colors)
        if step.motion is None:
            hold = HoldStage(f.name, plan.end_m, step.hold_s)
        else:
            with clock("trajectories"):
                try:
                    hold = moving_hold(f.name, plan.end_m, step.hold_s, step.motion, limits, flying)
                except InputError as exc:
                    raise type(exc)(f"{spec.path}: formation[{index + 1}].motion: {exc}") from None
        hold_start, _ = add([hold], f.name, "hold")
        if step.wave is not None:
            goals = f.points_m[plan.assignment.goal_of_drone[flying]]  # the wave moves with the formation
            times, keyed = wave_keys(step.wave, goals, colors[flying], step.hold_s)
            for dt, row in zip(times, keyed):
                frame = colors.copy()
                frame[flying] = row
                lights.key(hold_start + dt, frame)
        pos, members = hold.end_m, flying
    # With one formation the way back is the way there transposed: start from its duals.
    warm = plan.assignment.reversed() if len(formations) == 1 else None
    back = plan_transition(
        "return to staging", pos, members, staging, None, limits, limits.downwash_ratio, stopwatch, warm
    )
    start, end = add(back.stages, "return", "return", back.report)
    say("return to staging: assigned and certified")
    lights.key(start, lights.current)
    lights.key(end, np.zeros((n, 3), dtype=np.uint8))
    if back.repaired:
        repaired.append("return")
    with clock("trajectories"):
        landing = line("landing", back.end_m, back.end_m - lift, limits)
    add([landing], "landing", "landing")

    trajectory = Trajectory(tuple(stages))
    budget.check_duration(
        trajectory.duration_s, f"{spec.path}: [limits]", "raise limits.v_xy_mps, v_z_mps, a_mps2 or j_mps3"
    )
    with clock("certificate"):
        separation = merge(*zip(*reports))
    with clock("trajectories"):
        kinematics = limits_report(trajectory)
    return Show(
        spec.name,
        trajectory,
        lights.build(),
        slots,
        limits,
        spec.frame,
        tuple(phases),
        separation,
        kinematics,
        tuple(repaired),
        default_fence(trajectory, spec.limits),
    )
