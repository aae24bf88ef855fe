"""Vectorised 6-DOF quadrotors with a PX4-like cascaded controller (NED, SI units).

Rigid bodies with the paper's parameters (UATG table II): four rotors in plus configuration,
thrust k_f w^2 and drag torque k_m w^2 per rotor, rotor speeds limited to 860.17 rad/s. The
controller is PX4's cascade: position P -> velocity PID with acceleration feed-forward -> thrust
vector and attitude -> body-rate P -> torques -> mixer -> rotor speeds. Everything is arrays over
vehicles; integration is semi-implicit Euler at ``rate_hz``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    vel_p: float = 2.2
    vel_i: float = 0.4
    att_p: float = 8.0  # 1/s
    rate_p: float = 25.0  # 1/s
    max_tilt_rad: float = np.radians(40)
    max_vel_xy: float = 12.0
    max_vel_z: float = 3.0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (np.cross costs more than the arithmetic on small rows)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _rotate_by(rot: np.ndarray, w: np.ndarray) -> np.ndarray:
    """rot @ (I + [w]x), the first-order update of a rotation by a small body rotation w."""
    out = rot.copy()
    out[:, :, 0] += rot[:, :, 1] * w[:, None, 2] - rot[:, :, 2] * w[:, None, 1]
    out[:, :, 1] += rot[:, :, 2] * w[:, None, 0] - rot[:, :, 0] * w[:, None, 2]
    out[:, :, 2] += rot[:, :, 0] * w[:, None, 1] - rot[:, :, 1] * w[:, None, 0]
    return out


class Quadrotors:
    """N vehicles. Setpoints: position, velocity and acceleration feed-forward (NED), and yaw;
    NaN in a setpoint component means "not controlled" (PX4's type mask)."""

    def __init__(self, n: int, airframe: Airframe = Airframe(), gains: Gains = Gains(), rate_hz: float = 250.0) -> None:
        self.n, self.af, self.k, self.dt = n, airframe, gains, 1.0 / rate_hz
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.rot = np.tile(np.eye(3), (n, 1, 1))  # body to NED
        self.omega = np.zeros((n, 3))
        self.rotor = np.zeros((n, 4))
        self.armed = np.zeros(n, dtype=bool)
        self.motor_ok = np.ones((n, 4), dtype=bool)
        self.sp_pos = np.full((n, 3), np.nan)
        self.sp_vel = np.zeros((n, 3))
        self.sp_acc = np.zeros((n, 3))
        self.sp_yaw = np.zeros(n)
        self.vel_int = np.zeros((n, 3))
        self.battery = np.ones(n)  # fraction
        self.wind = np.zeros((n, 3))
        self.t = 0.0
        self._steps = 0
        w = self.af.thrust_coeff
        l, km = self.af.arm_m, self.af.drag_coeff
        # Plus configuration: rotors front, right, back, left (FRD body); 1 and 3 spin one way.
        self.mix = np.array([[w, w, w, w], [0, -l * w, 0, l * w], [l * w, 0, -l * w, 0], [km, -km, km, -km]])
        self.unmix = np.linalg.inv(self.mix)

    @property
    def on_ground(self) -> np.ndarray:
        return self.pos[:, 2] >= -1e-3

    def yaw(self) -> np.ndarray:
        return np.arctan2(self.rot[:, 1, 0], self.rot[:, 0, 0])

    def euler(self) -> np.ndarray:
        r = self.rot
        roll = np.arctan2(r[:, 2, 1], r[:, 2, 2])
        pitch = -np.arcsin(np.clip(r[:, 2, 0], -1, 1))
        return np.column_stack([roll, pitch, self.yaw()])

    def step(self, steps: int = 1) -> None:
        for _ in range(steps):
            self._step()

    def _control(self) -> tuple[np.ndarray, np.ndarray]:
        k, m = self.k, self.af.mass_kg
        has_pos = ~np.isnan(self.sp_pos)
        vel_cmd = np.where(has_pos, k.pos_p * (np.nan_to_num(self.sp_pos) - self.pos), 0.0) + np.nan_to_num(self.sp_vel)
        xy = np.linalg.norm(vel_cmd[:, :2], axis=1, keepdims=True)
        vel_cmd[:, :2] *= np.minimum(1.0, k.max_vel_xy / np.maximum(xy, 1e-9))
        vel_cmd[:, 2] = np.clip(vel_cmd[:, 2], -k.max_vel_z, k.max_vel_z)
        err = vel_cmd - self.vel
        self.vel_int = np.clip(self.vel_int + err * self.dt, -2, 2) * self.armed[:, None]
        acc_cmd = k.vel_p * err + k.vel_i * self.vel_int + np.nan_to_num(self.sp_acc)
        force = m * (acc_cmd - np.array([0, 0, G]))  # desired force, NED (points up: negative z)
        # Limit tilt: keep the vertical component, shrink the horizontal one.
        up = -force[:, 2]
        up = np.maximum(up, 0.1 * m * G)
        horiz = np.linalg.norm(force[:, :2], axis=1)
        cap = up * np.tan(k.max_tilt_rad)
        force[:, :2] *= np.minimum(1.0, cap / np.maximum(horiz, 1e-9))[:, None]
        force[:, 2] = -up
        z_b = -force / np.linalg.norm(force, axis=1, keepdims=True)  # thrust acts along body -z
        yaw = self.sp_yaw
        x_c = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(self.n)])
        y_b = _cross(z_b, x_c)
        y_b /= np.linalg.norm(y_b, axis=1, keepdims=True)
        x_b = _cross(y_b, z_b)
        r_des = np.stack([x_b, y_b, z_b], axis=2)
        e_r = r_des.transpose(0, 2, 1) @ self.rot - self.rot.transpose(0, 2, 1) @ r_des
        e_att = 0.5 * np.stack([e_r[:, 2, 1], e_r[:, 0, 2], e_r[:, 1, 0]], axis=1)
        rate_cmd = -k.att_p * e_att
        inertia = np.array(self.af.inertia_kgm2)
        torque = inertia * k.rate_p * (rate_cmd - self.omega) + _cross(self.omega, inertia * self.omega)
        collective = np.einsum("ij,ij->i", force, -self.rot[:, :, 2])  # the part of the force thrust can give
        return np.maximum(collective, 0.0), torque

    def _step(self) -> None:
        af, dt = self.af, self.dt
        thrust, torque = self._control()
        wrench = np.column_stack([thrust, torque])
        w2 = np.clip(wrench @ self.unmix.T, 0.0, af.max_rotor_rad_s**2)
        w2 *= (self.armed[:, None] & self.motor_ok) & (self.battery[:, None] > 0)
        self.rotor = np.sqrt(w2)
        f = w2 @ self.mix.T  # achieved thrust and torques
        thrust_ned = -self.rot[:, :, 2] * f[:, :1]
        drag = -af.linear_drag * (self.vel - self.wind)
        acc = (thrust_ned + drag) / af.mass_kg + np.array([0.0, 0.0, G])
        inertia = np.array(af.inertia_kgm2)
        alpha = (f[:, 1:] - _cross(self.omega, inertia * self.omega)) / inertia
        self.omega += alpha * dt
        self.rot = _rotate_by(self.rot, self.omega * dt)
        self._steps += 1
        if self._steps % 25 == 0:  # re-orthonormalise the first-order rotation updates
            u, _, vt = np.linalg.svd(self.rot)
            self.rot = u @ vt
        self.vel += acc * dt
        self.pos += self.vel * dt
        ground = self.pos[:, 2] > 0
        if ground.any():  # ground contact: no sinking, friction stops the slide, it settles level
            self.pos[ground, 2] = 0.0
            self.vel[ground] *= 0.0
            self.omega[ground] *= 0.0
            level = ground & ~self.armed
            self.rot[level] = np.eye(3) @ _yaw_matrix(self.yaw()[level])
        flying = self.armed & ~self.on_ground
        self.battery = np.maximum(0.0, self.battery - flying * dt / af.flight_time_s)
        self.t += dt


def _yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], 1)
