"""Cascaded PID controller of the quadrotor: position -> attitude -> body torques.

Pure numpy on state arrays (no pybullet, no env), in the style of gym-pybullet-drones'
``DSLPIDControl``: the outer loop turns the position error into a desired force vector
(PID + feed-forward + gravity), which fixes the collective thrust and the desired body z
axis (tilt limited); the inner loop is a PD on the geometric attitude error
``e_R = vee(R_d^T R - R^T R_d) / 2`` (Lee et al. 2010) returning body torques.

Frames: world (z up); body frame x forward, z along the thrust. Units: m, s, rad, N, N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import ControllerConfig, UAVConfig

__all__ = ["CascadedPID", "ControlOutput", "quat_to_matrix"]

GRAVITY = 9.81


def _cross(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs ~20x more for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix (body -> world) of a pybullet quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass
class ControlOutput:
    thrust: float
    """Collective thrust [N] along the body z axis."""
    torque: np.ndarray
    """Body torques [N m]."""
    tilt_cmd: float
    """Commanded tilt [rad] (for diagnostics)."""


class CascadedPID:
    """Position PID -> desired attitude + thrust -> attitude PD -> torques.

    Parameters
    ----------
    gains : ControllerConfig
    uav : UAVConfig
        Mass, inertia and actuator limits.
    dt : float
        Control period [s].
    """

    def __init__(self, gains: ControllerConfig, uav: UAVConfig, dt: float):
        self.g = gains
        self.mass = uav.mass
        self.inertia = np.asarray(uav.inertia, float)
        self.max_thrust = uav.thrust_to_weight * uav.mass * GRAVITY
        self.max_torque = np.asarray(uav.max_torque, float)
        self.dt = float(dt)
        self.kp, self.ki, self.kd = (np.asarray(v, float) for v in (gains.pos_kp, gains.pos_ki, gains.pos_kd))
        self.akp, self.akd = np.asarray(gains.att_kp, float), np.asarray(gains.att_kd, float)
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(3)

    def compute(self, pos, vel, rot: np.ndarray, omega_body, ref_pos, ref_vel=None, ref_acc=None, yaw: float = 0.0) -> ControlOutput:
        """One control update.

        Parameters
        ----------
        pos, vel : (3,) arrays
            Estimated position [m] and velocity [m/s] in the world frame.
        rot : (3, 3) array
            Attitude, body -> world.
        omega_body : (3,) array
            Angular velocity [rad/s] in the body frame.
        ref_pos, ref_vel, ref_acc : (3,) arrays
            Reference position, velocity and acceleration (feed-forward).
        yaw : float
            Desired heading [rad].
        """
        ref_vel = np.zeros(3) if ref_vel is None else np.asarray(ref_vel, float)
        ref_acc = np.zeros(3) if ref_acc is None else np.asarray(ref_acc, float)
        e = np.asarray(ref_pos, float) - np.asarray(pos, float)
        lim = self.g.integral_limit
        self.integral = np.minimum(np.maximum(self.integral + e * self.dt, -lim), lim)
        acc = self.kp * e + self.ki * self.integral + self.kd * (ref_vel - np.asarray(vel, float)) + ref_acc
        force = self.mass * (acc + np.array([0.0, 0.0, GRAVITY]))
        # Tilt limit: keep the vertical component, shrink the horizontal one.
        fz = max(force[2], 0.1 * self.mass * GRAVITY)
        fh = force[:2]
        hmax = fz * np.tan(self.g.max_tilt)
        nh = float(np.hypot(*fh))
        if nh > hmax:
            fh = fh * (hmax / nh)
        force = np.array([fh[0], fh[1], fz])
        z_d = force / math.sqrt(float(force @ force))
        x_c = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        y_d = _cross(z_d, x_c)
        y_d /= math.sqrt(float(y_d @ y_d))
        x_d = _cross(y_d, z_d)
        rot_d = np.array([x_d, y_d, z_d]).T
        thrust = min(max(float(force @ rot[:, 2]), 0.0), self.max_thrust)
        err = rot_d.T @ rot - rot.T @ rot_d
        e_r = 0.5 * np.array([err[2, 1], err[0, 2], err[1, 0]])
        w = np.asarray(omega_body, float)
        torque = self.inertia * (-self.akp * e_r - self.akd * w) + _cross(w, self.inertia * w)
        torque = np.minimum(np.maximum(torque, -self.max_torque), self.max_torque)
        return ControlOutput(thrust, torque, math.acos(min(max(float(z_d[2]), -1.0), 1.0)))
