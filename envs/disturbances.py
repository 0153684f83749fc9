"""Seeded disturbances of the tethered UAV in a confined stairwell.

All randomness comes from the ``numpy.random.Generator`` handed in (the env's
``np_random``), drawn in a fixed order per control step, so a seed fixes a trial. The
inputs are physical quantities measured in the simulation (clearance to the real
geometry, ray-cast gap widths, ray-cast line of sight, pybullet tether contacts), never
the planner's features or risk curves. Magnitudes: :class:`envs.config.DisturbanceConfig`.

Models and their physical reasoning
-----------------------------------
Confined-flow turbulence
    Rotor downwash that hits a nearby surface recirculates into the rotor disc (ground /
    ceiling / wall effect), and in a narrow gap the UAV's own wake has nowhere to go.
    Modelled as an Ornstein-Uhlenbeck force (correlation time ``turbulence_tau``) with
    std ``m g (base + wall exp(-c / wall_scale) + gap exp(-(w - 2 r) / gap_scale))``,
    ``c`` the surface clearance [m] and ``w`` the narrowest ray-cast free width through
    the UAV [m], plus a proportional torque (uneven inflow across the rotors).
Localisation noise
    The UAV is localised by the ground robot's camera (and the tether angle): the error
    is an OU process whose std grows as the UAV is occluded, ``loc_noise_base +
    loc_noise_vis (1 - v)`` with ``v`` the share of free camera rays to the UAV (centre
    and +-radius on each axis). Walls block a ray; so does a railing bar passing within
    ``rail_clutter`` of it: the tracker segments the UAV's silhouette against the
    background, and a bar across or right next to the silhouette breaks the segment (the
    planner's grid, inflated by the UAV radius, treats railings as near-solid for the
    same reason). The std also grows with the span, ``loc_noise_range`` per metre of
    tether paid out (the tether-angle estimate, position = exit angles x paid-out length,
    turns an angle error into a metric error proportional to the length, and the cable
    sags more over a longer span). The fused estimate leans on the tether as far as the
    camera is occluded, so it carries the bias ``(1 - v) e`` with ``e`` the error of the
    tether-angle estimate of the *simulated* cable (:meth:`envs.tether.Tether.angle_estimate`:
    the cable's exit direction at the anchor times the paid-out length, which sag and a
    bend over an edge make wrong). The controller sees the estimate, ``loc_latency`` old.
Tether drag, tension and sway
    The chain's own mass and link damping (see :mod:`envs.tether`) grow with its length;
    in addition the spool's tension, ``tether_pull`` per metre paid out, pulls the UAV
    towards the anchor, and the cable sways in the recirculating rotor wash of the
    stairwell: every metre of it catches gusts, and a longer span swings with a longer
    period and larger amplitude, so the tug it passes to the UAV is an OU force (time
    constant ``turbulence_tau``) of std ``m g tether_sway L`` for ``L`` metres paid out.
Snagging
    Each link touching an obstacle catches (is pinned) at hazard ``snag_rate``, held by a
    constraint of limited force (exponential, mean ``snag_hold``); it lets go when the pull
    drags the link ``snag_slip`` off its pin (:meth:`envs.tether.Tether.slipped`). What a
    snag does to the flight is physics: the pinned cable pulls the UAV through the chain.

No disturbance takes a lattice feature (turn angle, move length in cells, a contact count
from :mod:`risk`) as input; the flight's own dynamics make sharp turns and fast moves hard
(:mod:`envs.flight`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import DisturbanceConfig

__all__ = ["Disturbances", "DisturbanceSample"]

GRAVITY = 9.81


@dataclass
class DisturbanceSample:
    force: np.ndarray
    """Disturbance force [N], world."""
    torque: np.ndarray
    """Disturbance torque [N m], world."""
    loc_error: np.ndarray
    """Position estimate error [m] (estimate - truth)."""
    vel_error: np.ndarray
    """Velocity estimate error [m/s]."""
    turbulence_std: float
    """Current turbulent force std [N] (diagnostics)."""


class Disturbances:
    """Stateful, seeded disturbance processes for one trial.

    Parameters
    ----------
    cfg : DisturbanceConfig
    mass, radius : float
        UAV mass [kg] and radius [m].
    rng : numpy.random.Generator
    """

    def __init__(self, cfg: DisturbanceConfig, mass: float, radius: float, rng: np.random.Generator):
        self.cfg = cfg
        self.mg = mass * GRAVITY
        self.radius = radius
        self.rng = rng
        self.turb = np.zeros(3)
        self.sway = np.zeros(3)
        self.turb_t = np.zeros(3)
        self.loc = np.zeros(3)
        self.bias = np.zeros(3)

    def step(self, dt: float, clearance: float, gap_width: float, visibility: float,
             tether_length: float, to_anchor: np.ndarray, tether_error: np.ndarray | None = None) -> DisturbanceSample:
        """Advance all processes by ``dt`` and return the current disturbance.

        Parameters
        ----------
        clearance : float
            Distance [m] from the UAV surface to the nearest obstacle surface.
        gap_width : float
            Narrowest free width [m] through the UAV (ray casts in opposite directions).
        visibility : float
            Share [0, 1] of unobstructed camera rays to the UAV.
        tether_length : float
            Paid-out tether [m] (0 without tether).
        to_anchor : (3,) array
            Unit vector from the UAV to the anchor (direction of the spool tension).
        tether_error : (3,) array or None
            Error [m] of the tether-angle estimate of the simulated cable
            (:meth:`envs.tether.Tether.angle_estimate` minus the true position). The fused
            estimate leans on the tether as far as the camera is occluded, so its bias is
            ``(1 - visibility) tether_error``. None: no tether, no bias.
        """
        c = self.cfg
        sigma = self.mg * c.turbulence_level * (
            c.turbulence_base
            + c.turbulence_wall * np.exp(-max(clearance, 0.0) / c.wall_scale)
            + c.turbulence_gap * np.exp(-max(gap_width - 2 * self.radius, 0.0) / c.gap_scale)
        )
        self.turb = self._ou(self.turb, sigma, c.turbulence_tau, dt)
        self.turb_t = self._ou(self.turb_t, c.torque_ratio * sigma, c.turbulence_tau, dt)
        self.sway = self._ou(self.sway, self.mg * c.turbulence_level * c.tether_sway * tether_length, c.turbulence_tau, dt)
        sig_loc = (c.loc_noise_base + c.loc_noise_vis * (1.0 - min(max(float(visibility), 0.0), 1.0))
                   + c.loc_noise_range * tether_length)
        self.loc = self._ou(self.loc, sig_loc, c.loc_tau, dt)
        if tether_error is not None:
            self.bias = (1.0 - min(max(float(visibility), 0.0), 1.0)) * np.asarray(tether_error, float)
        vel_err = self.rng.normal(scale=c.vel_noise, size=3)
        pull = c.tether_pull * tether_length * np.asarray(to_anchor, float)
        return DisturbanceSample(self.turb + self.sway + pull, self.turb_t.copy(), self.loc + self.bias, vel_err, sigma)

    def snag_starts(self, touching: list[int], snagged, dt: float) -> list[tuple[int, float]]:
        """Touching links that catch this step (hazard ``snag_rate`` per
        link), each with its holding force [N] (exponential, mean ``snag_hold``). Whether
        a snag then matters is physics: the pinned cable pulls the UAV through the chain
        until the pull drags the link ``snag_slip`` off its pin."""
        p_snag = 1.0 - np.exp(-self.cfg.snag_rate * dt)
        out = []
        for link in touching:
            if link not in snagged and self.rng.random() < p_snag:
                out.append((link, self.cfg.snag_hold * self.rng.exponential()))
        return out

    def _ou(self, x: np.ndarray, sigma: float, tau: float, dt: float) -> np.ndarray:
        a = np.exp(-dt / tau)
        return a * x + sigma * np.sqrt(1 - a * a) * self.rng.normal(size=3)
