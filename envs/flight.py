"""The continuous-flight reference: one velocity-continuous setpoint through a path's cell
centres, a lattice move per ``move_time`` (``sim.flight: continuous``).

A *carrot* runs along the current leg ``a -> b`` at the leg's speed ``|b - a| / T`` and
parks at ``b`` after ``T = move_time``; the next leg starts from ``b`` when the UAV has
passed within ``acceptance_radius`` of it (PX4's mission logic: the vehicle does not stop
at a waypoint). The setpoint ``(p, v)`` given to the controller pursues the carrot
``(c, v_c)`` with first-order velocity dynamics::

    v_des = v_c + k (c - p),      a = (v_des - v) / tau,      k = 1 / (4 tau)

so in straight flight ``p = c`` (no lag), and at a corner the setpoint velocity turns onto
the new leg in about ``3 tau`` with the position error critically damped
(``tau e'' + e' + k e = 0``, damping ratio 1/(2 sqrt(k tau)) = 1). Velocity is continuous
at every waypoint; the acceleration asked for at a corner is about ``|v_out - v_in| / tau``:
a reversal of a face move at 0.5 m/s asks 10 m/s^2, a 90 degree turn 7 m/s^2, a straight
move nothing, while the vehicle's tilt limit allows g tan(0.5 rad) = 5.4 m/s^2. So a sharp
turn at speed overshoots the corner, and a longer (faster) move overshoots further and
drags the cable faster; nothing here reads a turn angle or a move length.

Pure Python floats on 3-vectors; the simulator steps it once per control step.
"""

from __future__ import annotations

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
    """

    def __init__(self, move_time: float, tau: float, position):
        if move_time <= 0 or tau <= 0:
            raise ValueError(f"move_time and tau must be > 0, got {move_time}, {tau}")
        self.move_time = float(move_time)
        self.tau = float(tau)
        self.k = 1.0 / (4.0 * self.tau)
        # 3-vectors as float triples: the same IEEE operations as on arrays, several times
        # cheaper per step (the simulator steps this 48 times a simulated second).
        self._p = _triple(position)
        self._v = (0.0, 0.0, 0.0)
        self._a = self._p
        self._b = self._p
        self.t = self.move_time  # parked

    @property
    def p(self) -> np.ndarray:
        """Setpoint position [m], world."""
        return np.array(self._p)

    @property
    def v(self) -> np.ndarray:
        """Setpoint velocity [m/s], world."""
        return np.array(self._v)

    def start_leg(self, a, b) -> None:
        """Begin the leg ``a -> b`` [m] now (the carrot jumps to ``a``; the setpoint does not)."""
        self._a = _triple(a)
        self._b = _triple(b)
        self.t = 0.0

    @property
    def parked(self) -> bool:
        """True once the carrot has reached the end of the leg."""
        return self.t >= self.move_time

    def step(self, dt: float) -> tuple[tuple, tuple, tuple]:
        """Advance by ``dt`` [s]; returns setpoint position [m], velocity [m/s] and the
        acceleration [m/s^2] it was advanced with (the controller's feed-forward), each a
        float triple, world frame."""
        # The carrot at the start of the step, the setpoint advanced semi-implicitly: in
        # straight flight both move by v_c dt, so the setpoint stays on the carrot.
        T, k, tau = self.move_time, self.k, self.tau
        s = self.t / T
        moving = s < 1.0
        out_p, out_v, out_a = [], [], []
        for a, b, p, v in zip(self._a, self._b, self._p, self._v):
            c = a + s * (b - a)
            v_c = (b - a) / T if moving else 0.0
            acc = (v_c + k * (c - p) - v) / tau
            v = v + acc * dt
            out_p.append(p + v * dt)
            out_v.append(v)
            out_a.append(acc)
        self._p, self._v = tuple(out_p), tuple(out_v)
        self.t = min(self.t + dt, T)
        return self._p, self._v, tuple(out_a)


def _triple(v) -> tuple[float, float, float]:
    x, y, z = np.asarray(v, float).tolist()
    return x, y, z
