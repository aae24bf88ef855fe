"""Vectorised 6-DOF quadrotors with a PX4-like cascaded controller (NED, SI units).

Rigid bodies with the paper's parameters (UATG table II): four rotors in plus configuration,
thrust k_f w^2 and drag torque k_m w^2 per rotor, rotor speeds limited to 860.17 rad/s. The
controller is PX4's cascade: position P -> velocity PID with acceleration feed-forward -> thrust
vector and attitude -> body-rate P -> torques -> mixer -> rotor speeds. State is arrays over
vehicles; integration is semi-implicit Euler at ``rate_hz``, compiled with numba (at 50
vehicles a step costs about 20 us, against 0.7 ms for the same arithmetic on numpy arrays).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from fleet.vehicle_params import PX4_VELOCITY_DEFAULTS

G = 9.80665


@dataclass(frozen=True)
class Airframe:
    mass_kg: float = 1.79
    arm_m: float = 0.18
    inertia_kgm2: tuple[float, float, float] = (1.335e-2, 1.335e-2, 2.465e-2)
    thrust_coeff: float = 8.82e-6  # N / (rad/s)^2
    drag_coeff: float = 1.09e-7  # N m / (rad/s)^2
    max_rotor_rad_s: float = 860.1681
    linear_drag: float = 0.25  # N per m/s, body drag
    flight_time_s: float = 28 * 60.0


@dataclass(frozen=True)
class Gains:
    pos_p: float = 1.0
    #: PX4's defaults: MPC_XY_VEL_P_ACC 1.8, MPC_Z_VEL_P_ACC 4, MPC_XY_VEL_I_ACC 0.4, MPC_Z_VEL_I_ACC 2.
    vel_p_xy: float = 1.8
    vel_p_z: float = 4.0
    vel_i_xy: float = 0.4
    vel_i_z: float = 2.0
    att_p: float = 8.0  # 1/s
    rate_p: float = 25.0  # 1/s
    max_tilt_rad: float = np.radians(40)


class Quadrotors:
    """N vehicles. Setpoints: position, velocity and acceleration feed-forward (NED), and yaw;
    NaN in a setpoint component means "not controlled" (PX4's type mask).

    ``vel_limit`` (N, 3): the velocity setpoint's bounds, horizontal, up and down (m/s), applied
    to feed-forward plus position correction as PX4's position controller does; up may be
    negative (PX4's takeoff ramp starts by pushing down). ``thrust_on``: False while PX4 keeps a
    vehicle on the ground (spooling up, waiting for a setpoint that asks it to take off)."""

    def __init__(self, n: int, airframe: Airframe = Airframe(), gains: Gains = Gains(), rate_hz: float = 250.0) -> None:
        self.n, self.af, self.k, self.dt = n, airframe, gains, 1.0 / rate_hz
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.rot = np.tile(np.eye(3), (n, 1, 1))  # body to NED
        self.omega = np.zeros((n, 3))
        self.rotor = np.zeros((n, 4))
        self.armed = np.zeros(n, dtype=bool)
        self.thrust_on = np.ones(n, dtype=bool)
        self.vel_limit = np.tile(list(PX4_VELOCITY_DEFAULTS.values()), (n, 1))
        self.motor_ok = np.ones((n, 4), dtype=bool)
        self.sp_pos = np.full((n, 3), np.nan)
        self.sp_vel = np.zeros((n, 3))
        self.sp_acc = np.zeros((n, 3))
        self.sp_yaw = np.zeros(n)
        self.vel_int = np.zeros((n, 3))
        self.battery = np.ones(n)  # fraction
        self.wind = np.zeros((n, 3))
        #: Each vehicle's heading estimate minus its true heading (rad): the thrust PX4 asks for
        #: points that much off in the horizontal plane (SIH's estimate drifted 10-26 degrees).
        self.heading_error = np.zeros(n)
        self.t = 0.0
        self._steps = 0
        w = self.af.thrust_coeff
        arm, km = self.af.arm_m, self.af.drag_coeff
        # Plus configuration: rotors front, right, back, left (FRD body); 1 and 3 spin one way.
        self.mix = np.array([[w, w, w, w], [0, -arm * w, 0, arm * w], [arm * w, 0, -arm * w, 0], [km, -km, km, -km]])
        self.unmix = np.linalg.inv(self.mix)

    @property
    def on_ground(self) -> np.ndarray:
        return self.pos[:, 2] >= -1e-3

    def euler_of(self, i: int) -> tuple[float, float, float]:
        """Roll, pitch, yaw of vehicle i (one vehicle's telemetry message needs no fleet arrays)."""
        r = self.rot[i]
        return (math.atan2(r[2, 1], r[2, 2]), -math.asin(min(max(r[2, 0], -1.0), 1.0)), math.atan2(r[1, 0], r[0, 0]))

    def step(self, steps: int = 1) -> None:
        af, k = self.af, self.k
        gains = (k.pos_p, k.vel_p_xy, k.vel_p_z, k.vel_i_xy, k.vel_i_z, k.att_p, k.rate_p, k.max_tilt_rad)
        _integrate(
            steps,
            self._steps,
            self.dt,
            self.pos,
            self.vel,
            self.rot,
            self.omega,
            self.rotor,
            self.armed,
            self.thrust_on,
            self.vel_limit,
            self.motor_ok,
            self.sp_pos,
            self.sp_vel,
            self.sp_acc,
            self.sp_yaw,
            self.vel_int,
            self.battery,
            self.wind,
            self.heading_error,
            af.mass_kg,
            np.array(af.inertia_kgm2),
            af.max_rotor_rad_s,
            af.linear_drag,
            af.flight_time_s,
            gains,
            self.mix,
            self.unmix,
        )
        self._steps += steps
        self.t += steps * self.dt


#: Below this height (m) a vehicle taking off or landing gets no horizontal control, as PX4 keeps
#: it level until its takeoff ramp is done: tilting on the ground tips it, not moves it.
LIFTOFF_M = 0.2


@njit(cache=True)
def _allocate(unmix, wrench, top, w2, rp, yw):  # pragma: no cover - compiled
    """Rotor speeds squared (into ``w2``, each in [0, top]) for (thrust, roll, pitch, yaw), with
    PX4's priorities when they do not all fit: roll and pitch first (their spread scaled to the
    range, the thrust shifted to make room), yaw with what is left. Clipping each rotor alone
    could turn a large roll-and-pitch demand into pure yaw, leaving the vehicle unable to tilt."""
    for m in range(4):
        rp[m] = unmix[m, 1] * wrench[1] + unmix[m, 2] * wrench[2]
        yw[m] = unmix[m, 3] * wrench[3]
    spread = rp.max() - rp.min()
    if spread > top:
        for m in range(4):
            rp[m] *= top / spread
    for m in range(4):
        w2[m] = unmix[m, 0] * wrench[0] + rp[m]
    shift = max(w2.max() - top, 0.0) - max(-w2.min(), 0.0)
    k = 1.0
    for m in range(4):
        w2[m] -= shift
        if yw[m] > 0:
            k = min(k, (top - w2[m]) / yw[m])
        elif yw[m] < 0:
            k = min(k, -w2[m] / yw[m])
    k = max(k, 0.0)
    for m in range(4):
        w2[m] = min(max(w2[m] + k * yw[m], 0.0), top)


@njit(cache=True)
def _integrate(
    steps,
    step0,
    dt,
    pos,
    vel,
    rot,
    omega,
    rotor,
    armed,
    thrust_on,
    vel_limit,
    motor_ok,
    sp_pos,
    sp_vel,
    sp_acc,
    sp_yaw,
    vel_int,
    battery,
    wind,
    heading_error,
    mass,
    inertia,
    max_rotor,
    linear_drag,
    flight_time,
    gains,
    mix,
    unmix,
):  # pragma: no cover - compiled
    """``steps`` physics steps of every vehicle: the controller and the rigid body, one vehicle at
    a time in scalar code (the same arithmetic as the array code it replaced, without its
    per-operation overhead on small arrays)."""
    pos_p, vel_p_xy, vel_p_z, vel_i_xy, vel_i_z, att_p, rate_p, max_tilt = gains
    tan_tilt = np.tan(max_tilt)
    vc, err, force, zb, yb, xb, tq, acc = (
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(3),
    )
    wrench, w2, f, rp, yw = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    rdes, er, r_old = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for step in range(step0 + 1, step0 + steps + 1):
        for i in range(len(pos)):
            # --- controller: position P -> velocity PI + feed-forward -> thrust vector and attitude -> rates
            for k in range(3):
                target = sp_pos[i, k]
                vc[k] = (pos_p * (target - pos[i, k]) if not np.isnan(target) else 0.0) + (
                    0.0 if np.isnan(sp_vel[i, k]) else sp_vel[i, k]
                )
            xy = np.sqrt(vc[0] * vc[0] + vc[1] * vc[1])
            scale = min(1.0, vel_limit[i, 0] / max(xy, 1e-9))
            vc[0] *= scale
            vc[1] *= scale
            vc[2] = min(max(vc[2], -vel_limit[i, 1]), vel_limit[i, 2])  # NED: up is negative
            on = 1.0 if armed[i] and thrust_on[i] else 0.0
            for k in range(3):
                err[k] = vc[k] - vel[i, k]
                vel_int[i, k] = min(max(vel_int[i, k] + err[k] * dt, -2.0), 2.0) * on
                acc_ff = 0.0 if np.isnan(sp_acc[i, k]) else sp_acc[i, k]
                vel_p, vel_i = (vel_p_z, vel_i_z) if k == 2 else (vel_p_xy, vel_i_xy)
                force[k] = mass * (vel_p * err[k] + vel_i * vel_int[i, k] + acc_ff - (G if k == 2 else 0.0))
            if heading_error[i] != 0.0:  # attitude from a wrong heading: the thrust turns by its error
                c, s = np.cos(heading_error[i]), np.sin(heading_error[i])
                force[0], force[1] = c * force[0] + s * force[1], -s * force[0] + c * force[1]
            if pos[i, 2] > -LIFTOFF_M:  # taking off: like PX4's takeoff ramp, level, thrust only up
                force[0], force[1] = 0.0, 0.0
                vel_int[i, 0], vel_int[i, 1] = 0.0, 0.0
            up = max(-force[2], 0.1 * mass * G)
            horiz = np.sqrt(force[0] * force[0] + force[1] * force[1])
            scale = min(1.0, up * tan_tilt / max(horiz, 1e-9))
            force[0] *= scale
            force[1] *= scale
            force[2] = -up
            norm = np.sqrt(force[0] ** 2 + force[1] ** 2 + force[2] ** 2)
            for k in range(3):
                zb[k] = -force[k] / norm
            xc0, xc1 = np.cos(sp_yaw[i]), np.sin(sp_yaw[i])
            yb[0], yb[1], yb[2] = -zb[2] * xc1, zb[2] * xc0, zb[0] * xc1 - zb[1] * xc0
            norm = np.sqrt(yb[0] ** 2 + yb[1] ** 2 + yb[2] ** 2)
            for k in range(3):
                yb[k] /= norm
            xb[0], xb[1], xb[2] = (
                yb[1] * zb[2] - yb[2] * zb[1],
                yb[2] * zb[0] - yb[0] * zb[2],
                yb[0] * zb[1] - yb[1] * zb[0],
            )
            for r in range(3):
                rdes[r, 0], rdes[r, 1], rdes[r, 2] = xb[r], yb[r], zb[r]
            for a in range(3):
                for b in range(3):
                    s1 = 0.0
                    s2 = 0.0
                    for c in range(3):
                        s1 += rdes[c, a] * rot[i, c, b]
                        s2 += rot[i, c, a] * rdes[c, b]
                    er[a, b] = s1 - s2
            ea0, ea1, ea2 = 0.5 * er[2, 1], 0.5 * er[0, 2], 0.5 * er[1, 0]
            o0, o1, o2 = omega[i, 0], omega[i, 1], omega[i, 2]
            j0, j1, j2 = inertia[0] * o0, inertia[1] * o1, inertia[2] * o2
            gyro0, gyro1, gyro2 = o1 * j2 - o2 * j1, o2 * j0 - o0 * j2, o0 * j1 - o1 * j0
            tq[0] = inertia[0] * rate_p * (-att_p * ea0 - o0) + gyro0
            tq[1] = inertia[1] * rate_p * (-att_p * ea1 - o1) + gyro1
            tq[2] = inertia[2] * rate_p * (-att_p * ea2 - o2) + gyro2
            collective = -(force[0] * rot[i, 0, 2] + force[1] * rot[i, 1, 2] + force[2] * rot[i, 2, 2])
            # --- mixer and rotors
            wrench[0], wrench[1], wrench[2], wrench[3] = max(collective, 0.0), tq[0], tq[1], tq[2]
            _allocate(unmix, wrench, max_rotor * max_rotor, w2, rp, yw)
            for m in range(4):
                if not (armed[i] and thrust_on[i] and motor_ok[i, m] and battery[i] > 0):
                    w2[m] = 0.0
                rotor[i, m] = np.sqrt(w2[m])
            for m in range(4):
                s = 0.0
                for c in range(4):
                    s += mix[m, c] * w2[c]
                f[m] = s
            # --- rigid body, semi-implicit Euler
            for k in range(3):
                acc[k] = (-rot[i, k, 2] * f[0] - linear_drag * (vel[i, k] - wind[i, k])) / mass + (G if k == 2 else 0.0)
            omega[i, 0] += (f[1] - gyro0) / inertia[0] * dt
            omega[i, 1] += (f[2] - gyro1) / inertia[1] * dt
            omega[i, 2] += (f[3] - gyro2) / inertia[2] * dt
            w0, w1, w2_ = omega[i, 0] * dt, omega[i, 1] * dt, omega[i, 2] * dt
            for r in range(3):
                for c in range(3):
                    r_old[r, c] = rot[i, r, c]
            for r in range(3):
                rot[i, r, 0] = r_old[r, 0] + r_old[r, 1] * w2_ - r_old[r, 2] * w1
                rot[i, r, 1] = r_old[r, 1] + r_old[r, 2] * w0 - r_old[r, 0] * w2_
                rot[i, r, 2] = r_old[r, 2] + r_old[r, 0] * w1 - r_old[r, 1] * w0
            if step % 25 == 0:  # re-orthonormalise the first-order rotation updates
                u, _, vt = np.linalg.svd(rot[i].copy())
                rot[i] = u @ vt
            for k in range(3):
                vel[i, k] += acc[k] * dt
                pos[i, k] += vel[i, k] * dt
            if pos[i, 2] > 0:  # ground contact: no sinking, friction stops the slide, it stands level
                pos[i, 2] = 0.0
                for k in range(3):
                    vel[i, k] = 0.0
                    omega[i, k] = 0.0
                yaw = np.arctan2(rot[i, 1, 0], rot[i, 0, 0])
                c, s = np.cos(yaw), np.sin(yaw)
                rot[i, 0, 0], rot[i, 0, 1], rot[i, 0, 2] = c, -s, 0.0
                rot[i, 1, 0], rot[i, 1, 1], rot[i, 1, 2] = s, c, 0.0
                rot[i, 2, 0], rot[i, 2, 1], rot[i, 2, 2] = 0.0, 0.0, 1.0
            if armed[i] and pos[i, 2] < -1e-3:
                battery[i] = max(0.0, battery[i] - dt / flight_time)
