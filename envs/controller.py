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
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        )
    ).reshape(3, 3)


@dataclass
class ControlOutput:
    thrust: float
    """Collective thrust [N] along the body z axis."""
    torque: np.ndarray
    """Body torques [N m]."""
    tilt_cmd: float
    """Commanded tilt [rad] (for diagnostics)."""
    z_cmd: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Commanded body z axis (the thrust direction), world frame, unit."""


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
        # Per-axis float triples of the same values, for the float arithmetic of compute().
        self._kp, self._ki, self._kd = (tuple(np.broadcast_to(v, 3).tolist()) for v in (self.kp, self.ki, self.kd))
        self._akp, self._akd = (tuple(np.broadcast_to(v, 3).tolist()) for v in (self.akp, self.akd))
        self._inertia = tuple(np.broadcast_to(self.inertia, 3).tolist())
        self._max_torque = tuple(np.broadcast_to(self.max_torque, 3).tolist())
        self._fz_min = 0.1 * self.mass * GRAVITY
        self._tan_tilt = float(np.tan(self.g.max_tilt))
        self._yaw, self._x_c = 0.0, (float(np.cos(0.0)), float(np.sin(0.0)), 0.0)
        self.reset()

    def reset(self) -> None:
        self._integral = (0.0, 0.0, 0.0)

    @property
    def integral(self) -> np.ndarray:
        """Integral of the position error [m s], world frame."""
        return np.array(self._integral)

    def compute(self, pos, vel, rot: np.ndarray, omega_body, ref_pos, ref_vel=None, ref_acc=None, yaw: float = 0.0) -> ControlOutput:
        """One control update.

        Parameters
        ----------
        pos, vel : (3,) sequences
            Estimated position [m] and velocity [m/s] in the world frame.
        rot : (3, 3) array
            Attitude, body -> world.
        omega_body : (3,) sequence
            Angular velocity [rad/s] in the body frame.
        ref_pos, ref_vel, ref_acc : (3,) sequences
            Reference position, velocity and acceleration (feed-forward).
        yaw : float
            Desired heading [rad].

        The element-wise parts run on Python floats (the same IEEE operations, in the same
        order, as on arrays: bit-identical and a few times faster for 3-vectors); the dot
        products and matrix products stay numpy calls, because numpy's BLAS evaluates them
        with fused multiply-adds, which plain float arithmetic would not reproduce.
        """
        px, py, pz = _floats(pos)
        vx, vy, vz = _floats(vel)
        rx, ry, rz = _floats(ref_pos)
        rvx, rvy, rvz = (0.0, 0.0, 0.0) if ref_vel is None else _floats(ref_vel)
        rax, ray, raz = (0.0, 0.0, 0.0) if ref_acc is None else _floats(ref_acc)
        dt, lim = self.dt, self.g.integral_limit
        ex, ey, ez = rx - px, ry - py, rz - pz
        ix, iy, iz = self._integral
        ix = min(max(ix + ex * dt, -lim), lim)
        iy = min(max(iy + ey * dt, -lim), lim)
        iz = min(max(iz + ez * dt, -lim), lim)
        self._integral = (ix, iy, iz)
        (kpx, kpy, kpz), (kix, kiy, kiz), (kdx, kdy, kdz) = self._kp, self._ki, self._kd
        m = self.mass
        fx = m * ((kpx * ex + kix * ix + kdx * (rvx - vx) + rax) + 0.0)
        fy = m * ((kpy * ey + kiy * iy + kdy * (rvy - vy) + ray) + 0.0)
        fz = m * ((kpz * ez + kiz * iz + kdz * (rvz - vz) + raz) + GRAVITY)
        # Tilt limit: keep the vertical component, shrink the horizontal one.
        fz = max(fz, self._fz_min)
        hmax = fz * self._tan_tilt
        nh = float(np.hypot(fx, fy))
        if nh > hmax:
            s = hmax / nh
            fx, fy = fx * s, fy * s
        force = np.array((fx, fy, fz))
        n = math.sqrt(float(force @ force))
        zx, zy, zz = fx / n, fy / n, fz / n
        cx, cy, cz = self._heading(yaw)
        yx, yy, yzz = zy * cz - zz * cy, zz * cx - zx * cz, zx * cy - zy * cx
        y_d = np.array((yx, yy, yzz))
        n = math.sqrt(float(y_d @ y_d))
        yx, yy, yzz = yx / n, yy / n, yzz / n
        x_d = (yy * zz - yzz * zy, yzz * zx - yx * zz, yx * zy - yy * zx)
        rows_d = np.array([x_d, (yx, yy, yzz), (zx, zy, zz)])  # R_d^T (its rows: the desired axes)
        thrust = min(max(float(force @ rot[:, 2]), 0.0), self.max_thrust)
        # e_R = vee(R_d^T R - R^T R_d) / 2, and R^T R_d = (R_d^T R)^T: one product. numpy's
        # two products agree entry for entry (the same fused sums), so this is bit-identical.
        x = (rows_d @ rot).tolist()
        erx, ery, erz = 0.5 * (x[2][1] - x[1][2]), 0.5 * (x[0][2] - x[2][0]), 0.5 * (x[1][0] - x[0][1])
        wx, wy, wz = _floats(omega_body)
        (jx, jy, jz), (ax, ay, az), (dx, dy, dz) = self._inertia, self._akp, self._akd
        jwx, jwy, jwz = jx * wx, jy * wy, jz * wz
        tx = jx * (-ax * erx - dx * wx) + (wy * jwz - wz * jwy)
        ty = jy * (-ay * ery - dy * wy) + (wz * jwx - wx * jwz)
        tz = jz * (-az * erz - dz * wz) + (wx * jwy - wy * jwx)
        (mx, my, mz) = self._max_torque
        torque = np.array((min(max(tx, -mx), mx), min(max(ty, -my), my), min(max(tz, -mz), mz)))
        return ControlOutput(thrust, torque, math.acos(min(max(zz, -1.0), 1.0)), (zx, zy, zz))

    def _heading(self, yaw: float) -> tuple[float, float, float]:
        """The desired body x axis of heading ``yaw`` (numpy's cos/sin, cached)."""
        if yaw != self._yaw:
            self._yaw, self._x_c = yaw, (float(np.cos(yaw)), float(np.sin(yaw)), 0.0)
        return self._x_c


def _floats(v) -> tuple[float, float, float]:
    """A 3-vector as three Python floats."""
    if isinstance(v, tuple):
        return v
    if isinstance(v, np.ndarray):
        return tuple(v.tolist())
    x, y, z = v
    return float(x), float(y), float(z)
