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

Pure numpy on 3-vectors; the simulator steps it once per control step.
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
        self.p = np.array(position, float)
        self.v = np.zeros(3)
        self.a = self.p.copy()
        self.b = self.p.copy()
        self.t = self.move_time  # parked

    def start_leg(self, a, b) -> None:
        """Begin the leg ``a -> b`` [m] now (the carrot jumps to ``a``; the setpoint does not)."""
        self.a = np.array(a, float)
        self.b = np.array(b, float)
        self.t = 0.0

    @property
    def parked(self) -> bool:
        """True once the carrot has reached the end of the leg."""
        return self.t >= self.move_time

    def step(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by ``dt`` [s]; returns setpoint position [m], velocity [m/s] and the
        acceleration [m/s^2] it was advanced with (the controller's feed-forward)."""
        # The carrot at the start of the step, the setpoint advanced semi-implicitly: in
        # straight flight both move by v_c dt, so the setpoint stays on the carrot.
        s = self.t / self.move_time
        c = self.a + s * (self.b - self.a)
        v_c = (self.b - self.a) / self.move_time if s < 1.0 else np.zeros(3)
        acc = (v_c + self.k * (c - self.p) - self.v) / self.tau
        self.v = self.v + acc * dt
        self.p = self.p + self.v * dt
        self.t = min(self.t + dt, self.move_time)
        return self.p.copy(), self.v.copy(), acc
