"""The vehicle's own wake: rotor wash shed along the flown trajectory and met again.

The paper names the mechanism of its turn and long-path failures: "the turning and long
path have the potential of inducing extra turbulence in the confined staircase, therefore
the rotorcraft can no longer maintain stability" (Sec. V.C). A rotor moves air: by momentum
theory the induced velocity of a disc of area ``A`` carrying thrust ``T`` is
``v_i = sqrt(T / (2 rho A))``, 9.2 m/s for this vehicle in hover (1 kg, four 0.062 m
rotors). In free air the slipstream convects away in a fraction of a second; next to a
surface it is reflected and recirculates (ground, wall and ceiling effect), and that
turbulent air lingers where the vehicle has been. A vehicle that flies back into it (a
reversal, a tight turn, a hover or the stop at the last state next to a surface) meets an
unsteady inflow, and an unsteady inflow is an unsteady thrust.

Model (:class:`Wake`). Every ``shed_interval`` the vehicle leaves a *parcel* at its true
position: the lingering wash speed ``u0 = fraction * v_i(T)`` (``T`` the commanded thrust)
and a lifetime set by how confined the air is there,
``tau = free_decay + held_decay * exp(-c / hold_scale)`` with ``c`` the true clearance to
the nearest surface at shedding. Parcels do not move (their wash has convected away by the
time ``free_decay`` says so; what a surface holds stays by it), spread as
``width = core + spread * age``, and fade as ``exp(-age / tau)``. The wash felt at a point
``x`` is the lifetime-weighted sum over parcels older than ``min_age``::

    u(x) = sum_i u0_i * (1 - exp(-dt_shed / tau_i)) * exp(-age_i / tau_i) * exp(-|x - x_i|^2 / (2 width_i^2))

Each parcel stands for the wash of one shedding interval (its weight is the integral of
``exp(-s / tau) ds / tau`` over it), so ``u`` does not depend on the shedding rate: a vehicle
that hovers in one place feels ``u0 exp(-min_age / tau)``, about ``0.08 u0`` in free air and
``0.85 u0`` against a surface. The felt wash is updated at each shedding and held between. Younger wash than ``min_age`` is the vehicle's current
slipstream, which the thrust model and the near-surface turbulence terms of
:mod:`envs.disturbances` already carry. By the same momentum argument a change ``u`` in the
axial inflow changes the thrust by about ``T u / (2 v_h)`` (in axial climb the induced
velocity drops by half the climb speed; Leishman, *Principles of Helicopter
Aerodynamics*, ch. 2), so :mod:`envs.disturbances` adds ``m g u / (2 v_h)`` to the std of
the turbulent force (and ``torque_ratio`` times it to the torque): the re-met wash is
unsteady, so it buffets; its mean effect (re-ingested downwash against a ground cushion)
has no agreed sign in confinement and is left out.

Inputs: the vehicle's own true positions and commanded thrust, and the true clearance of
the simulated scene. Never a lattice turn angle or a move length: whatever turn or length
effect comes out of this is a finding (docs/simulator.md). The parcels live in a
fixed-size ring buffer and the felt wash is one vectorised pass over it.
"""

from __future__ import annotations

import math

import numpy as np

from .config import WakeConfig

__all__ = ["Wake", "induced_velocity"]


def induced_velocity(thrust: float, air_density: float, disc_area: float) -> float:
    """Momentum-theory induced velocity [m/s] of a rotor disc: ``sqrt(T / (2 rho A))``.

    ``thrust`` [N] (negative is clipped to 0), ``air_density`` [kg/m^3], ``disc_area`` [m^2]
    (all rotors together)."""
    return math.sqrt(max(float(thrust), 0.0) / (2.0 * air_density * disc_area))


class Wake:
    """Ring buffer of shed wash parcels for one trial.

    Parameters
    ----------
    cfg : WakeConfig
    control_dt : float
        Control period [s]; parcels are shed every ``round(shed_interval / control_dt)``
        control steps (at least 1).
    hover_thrust : float
        Weight of the vehicle [N]; sets ``v_h``, the induced velocity in hover, which turns
        a felt wash speed into a fraction of the thrust (:meth:`thrust_fraction`).
    """

    def __init__(self, cfg: WakeConfig, control_dt: float, hover_thrust: float):
        self.cfg = cfg
        self.every = max(1, int(round(cfg.shed_interval / control_dt)))
        self.dt_shed = self.every * control_dt
        """Time [s] between two parcels."""
        self.v_h = induced_velocity(hover_thrust, cfg.air_density, cfg.disc_area)
        """Induced velocity [m/s] in hover."""
        n = cfg.ring
        # Per parcel, in separate arrays (a numpy call per axis is cheaper than one on (n, 3)):
        # position, shedding time (-inf: an empty slot, whose weight is exp(-inf) = 0), the
        # factor u0 (1 - exp(-dt_shed / tau)) and 1 / tau fixed at shedding.
        self.x, self.y, self.z = np.zeros(n), np.zeros(n), np.zeros(n)
        self.born = np.full(n, -np.inf)
        self.gain = np.zeros(n)
        self.inv_tau = np.ones(n)
        self._next = 0
        self._steps = 0
        self.felt = 0.0
        """Wash speed [m/s] felt at the vehicle at the last :meth:`step`."""

    @property
    def active(self) -> bool:
        """False when the configuration sheds no wash (``fraction`` 0): no work per step."""
        return self.cfg.fraction > 0.0

    @property
    def pos(self) -> np.ndarray:
        """(ring, 3) parcel positions [m], world frame (slots in ring order)."""
        return np.stack([self.x, self.y, self.z], axis=1)

    def step(self, t: float, pos, thrust: float, clearance: float) -> float:
        """Every ``shed_interval``: shed a parcel at ``pos`` and update the wash [m/s] felt
        there; between two sheddings the felt wash is held (it changes on the scale of
        ``free_decay`` and the turbulence's 0.25 s, not of one 21 ms control step).

        Parameters
        ----------
        t : float
            Simulated time [s] of this control step.
        pos : (3,) sequence
            True position [m] of the vehicle, world frame.
        thrust : float
            Collective thrust [N] the rotors produce now (the last command).
        clearance : float
            True distance [m] from the vehicle's surface to the nearest obstacle surface.
        """
        if not self.active:
            return 0.0
        due = self._steps % self.every == 0
        self._steps += 1
        if not due:
            return self.felt
        c = self.cfg
        px, py, pz = (float(v) for v in pos)
        i = self._next
        tau = c.free_decay + c.held_decay * math.exp(-max(clearance, 0.0) / c.hold_scale)
        self.x[i], self.y[i], self.z[i], self.born[i] = px, py, pz, t
        # The parcel stands for the wash of one shedding interval: its weight is the integral
        # of exp(-s / tau) ds / tau over that interval, exact for any interval against tau.
        self.gain[i] = c.fraction * induced_velocity(thrust, c.air_density, c.disc_area) * -math.expm1(-self.dt_shed / tau)
        self.inv_tau[i] = 1.0 / tau
        self._next = (i + 1) % c.ring
        age = t - self.born
        dx, dy, dz = self.x - px, self.y - py, self.z - pz
        width = c.core + c.spread * age
        # exp(-age / tau - d^2 / (2 width^2)); young parcels (age < min_age) count 0. An empty
        # slot has age inf: width inf, d^2 / width^2 = 0, exp(-inf) = 0.
        e = np.exp(-(age * self.inv_tau + (dx * dx + dy * dy + dz * dz) / (2.0 * width * width)))
        self.felt = float(np.dot(self.gain * e, age >= c.min_age))
        return self.felt

    def thrust_fraction(self, felt: float | None = None) -> float:
        """Unsteady thrust [fraction of the hover thrust] that a felt wash ``felt`` [m/s]
        causes: ``u / (2 v_h)`` (momentum theory, see the module docstring)."""
        u = self.felt if felt is None else felt
        return u / (2.0 * self.v_h)
