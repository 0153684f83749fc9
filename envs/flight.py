"""The continuous-flight reference: one velocity-continuous setpoint through a path's cell
centres, a lattice move per ``move_time`` (``sim.flight: continuous``).

A *carrot* runs to the current state ``b`` at the move's speed ``|b - a| / T``
(``T = move_time``, ``a`` the previous state), from wherever the setpoint is when the move
begins, and parks at ``b``; the next move begins when the UAV has passed within
``acceptance_radius`` of ``b`` (PX4's mission logic: the vehicle does not stop at a
waypoint). The setpoint ``(p, v)`` given to the controller pursues the carrot
``(c, v_c)`` with first-order velocity dynamics::

    v_des = v_c + k (c - p),      a = (v_des - v) / tau,      k = 1 / (4 tau)

so in straight flight ``p = c`` (no lag), and at a corner the setpoint velocity turns onto
the new leg in about ``3 tau`` with the position error critically damped
(``tau e'' + e' + k e = 0``, damping ratio 1/(2 sqrt(k tau)) = 1). Velocity is continuous
at every waypoint. Unbounded, the acceleration asked for at a corner would be about
``|v_out - v_in| / tau``: a reversal of a face move at 0.5 m/s 10 m/s^2, a 90 degree turn
7 m/s^2, more than the 5.4 m/s^2 the vehicle's tilt limit allows (g tan 0.5 rad). As an
autopilot's trajectory generator does (PX4's jerk-limited setpoints, MPC_ACC_HOR), the
setpoint's acceleration is bounded, to ``max_accel`` (``sim.reference_max_accel``, 3 m/s^2):
the reference is feasible, so at a sharp corner the setpoint itself rounds the corner and
falls behind the carrot, and the vehicle follows the setpoint closely (docs/simulator.md,
the turn family in still air). What that costs is time and a wider corner, never a failure
by definition: no detector reads the setpoint (:mod:`envs.failure`). Nothing here reads a
turn angle or a move length.

Pure Python floats on 3-vectors; the simulator steps it once per control step.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LegReference"]


class LegReference:
    """Setpoint generator for continuous flight.

    Parameters
    ----------
    move_time : float
        Time [s] of every lattice move (the carrot's time along one leg).
    tau : float
        Time constant [s] of the setpoint velocity (``sim.reference_tau``).
    position : (3,) array
        Initial setpoint [m], world frame; the setpoint starts at rest.
    max_accel : float
        Bound [m/s^2] on the norm of the setpoint's acceleration (``sim.reference_max_accel``).
    """

    def __init__(self, move_time: float, tau: float, position, max_accel: float = math.inf):
        if move_time <= 0 or tau <= 0 or not max_accel > 0:
            raise ValueError(f"move_time, tau and max_accel must be > 0, got {move_time}, {tau}, {max_accel}")
        self.move_time = float(move_time)
        self.tau = float(tau)
        self.max_accel = float(max_accel)
        self._max_acc2 = self.max_accel**2
        self.k = 1.0 / (4.0 * self.tau)
        # 3-vectors as float triples: the same IEEE operations as on arrays, several times
        # cheaper per step (the simulator steps this 48 times a simulated second).
        self._p = _triple(position)
        self._v = (0.0, 0.0, 0.0)
        self._a = self._p
        self._b = self._p
        self._T = 0.0  # the current leg's duration [s]
        self.t = 0.0  # parked

    @property
    def p(self) -> np.ndarray:
        """Setpoint position [m], world."""
        return np.array(self._p)

    @property
    def v(self) -> np.ndarray:
        """Setpoint velocity [m/s], world."""
        return np.array(self._v)

    def start_leg(self, a, b) -> None:
        """Begin the move ``a -> b`` [m] now, at the move's speed ``|b - a| / move_time``.

        The carrot starts where the setpoint is (not at ``a``) and runs straight to ``b`` at
        that speed: a setpoint that fell behind at a corner is not made to surge, and in
        straight flight the carrot just carries on. The leg lasts ``|b - p| / speed``."""
        a, b = _triple(a), _triple(b)
        speed = math.dist(a, b) / self.move_time
        self._a = self._p
        self._b = b
        self._T = math.dist(self._p, b) / speed if speed > 0 else 0.0
        self.t = 0.0

    @property
    def parked(self) -> bool:
        """True once the carrot has reached the end of the leg."""
        return self.t >= self._T

    def step(self, dt: float) -> tuple[tuple, tuple, tuple]:
        """Advance by ``dt`` [s]; returns setpoint position [m], velocity [m/s] and the
        acceleration [m/s^2] it was advanced with (the controller's feed-forward, its norm at
        most ``max_accel``), each a float triple, world frame."""
        # The carrot at the start of the step, the setpoint advanced semi-implicitly: in
        # straight flight both move by v_c dt, so the setpoint stays on the carrot.
        T, k, tau = self._T, self.k, self.tau
        moving = self.t < T
        s = self.t / T if moving else 1.0
        acc = []
        for a, b, p, v in zip(self._a, self._b, self._p, self._v):
            c = a + s * (b - a)
            v_c = (b - a) / T if moving else 0.0
            acc.append((v_c + k * (c - p) - v) / tau)
        ax, ay, az = acc
        n2 = ax * ax + ay * ay + az * az
        if n2 > self._max_acc2:  # an autopilot's trajectory generator: a feasible setpoint
            f = self.max_accel / math.sqrt(n2)
            ax, ay, az = ax * f, ay * f, az * f
        (px, py, pz), (vx, vy, vz) = self._p, self._v
        vx, vy, vz = vx + ax * dt, vy + ay * dt, vz + az * dt
        self._p, self._v = (px + vx * dt, py + vy * dt, pz + vz * dt), (vx, vy, vz)
        self.t = min(self.t + dt, T)
        return self._p, self._v, (ax, ay, az)


def _triple(v) -> tuple[float, float, float]:
    x, y, z = np.asarray(v, float).tolist()
    return x, y, z
