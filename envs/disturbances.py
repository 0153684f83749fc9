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

The vehicle's own wake
    The wash the vehicle shed earlier and meets again (:mod:`envs.wake`: parcels along its
    true trajectory, from its thrust by momentum theory, held by nearby surfaces) adds
    ``m g u / (2 v_h)`` to the turbulent force's std (and its share to the torque's), ``u``
    the felt wash speed and ``v_h`` the induced velocity in hover. Not scaled by
    ``turbulence_level``: its size comes from momentum theory, not from the knob.

No disturbance takes a lattice feature (turn angle, move length in cells, a contact count
from :mod:`risk`) as input: whatever a sharp turn, a long move or a stop costs comes from
the flight (:mod:`envs.flight`), the cable and the vehicle's own wake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import DisturbanceConfig

__all__ = ["Disturbances", "DisturbanceSample"]

GRAVITY = 9.81


Vec3 = tuple[float, float, float]


@dataclass
class DisturbanceSample:
    force: Vec3
    """Disturbance force [N], world."""
    torque: Vec3
    """Disturbance torque [N m], world."""
    loc_error: Vec3
    """Position estimate error [m] (estimate - truth)."""
    vel_error: Vec3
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

    The processes are float triples: the simulator steps them 48 times a simulated second,
    and three Python floats cost a fraction of a 3-array's per-operation overhead with the
    same IEEE arithmetic. One step draws its 15 standard normals in one call, in the order
    turbulence force, turbulence torque, sway, localisation, velocity noise (the same stream
    as five draws of three).
    """

    def __init__(self, cfg: DisturbanceConfig, mass: float, radius: float, rng: np.random.Generator):
        self.cfg = cfg
        self.mg = mass * GRAVITY
        self.radius = radius
        self.rng = rng
        self._turb = self._sway = self._turb_t = self._loc = self._bias = (0.0, 0.0, 0.0)
        self._decay: dict[float, tuple[float, float, float, float]] = {}

    turb = property(lambda self: np.array(self._turb), doc="Turbulent force [N], world.")
    sway = property(lambda self: np.array(self._sway), doc="Cable sway force [N], world.")
    turb_t = property(lambda self: np.array(self._turb_t), doc="Turbulent torque [N m], world.")
    loc = property(lambda self: np.array(self._loc), doc="Localisation noise [m] (without the tether bias).")
    bias = property(lambda self: np.array(self._bias), doc="Tether-angle bias of the position estimate [m].")

    def _ou_coefficients(self, dt: float) -> tuple[float, float, float, float]:
        """``a = exp(-dt / tau)`` and ``sqrt(1 - a^2)`` of the turbulence and the localisation."""
        out = self._decay.get(dt)
        if out is None:
            a = np.exp(-dt / self.cfg.turbulence_tau)
            b = np.exp(-dt / self.cfg.loc_tau)
            out = (float(a), float(np.sqrt(1 - a * a)), float(b), float(np.sqrt(1 - b * b)))
            self._decay[dt] = out
        return out

    def step(self, dt: float, clearance: float, gap_width: float, visibility: float,
             tether_length: float, to_anchor, tether_error=None, wake: float = 0.0) -> DisturbanceSample:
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
        to_anchor : (3,) sequence
            Unit vector from the UAV to the anchor (direction of the spool tension).
        tether_error : (3,) sequence or None
            Error [m] of the tether-angle estimate of the simulated cable
            (:meth:`envs.tether.Tether.angle_estimate` minus the true position). The fused
            estimate leans on the tether as far as the camera is occluded, so its bias is
            ``(1 - visibility) loc_tether_bias tether_error``, followed with a first-order lag
            of time constant ``loc_tau`` (the estimator's smoothing). None: no tether, no bias.
        wake : float
            Unsteady thrust [fraction of the hover thrust] from the vehicle's own wash met
            again (:meth:`envs.wake.Wake.thrust_fraction`); added to the turbulent force's
            std as ``m g wake`` (and to the torque's through ``torque_ratio``). It comes
            from momentum theory, so the difficulty knob ``turbulence_level`` does not
            scale it.
        """
        c = self.cfg
        sigma = self.mg * c.turbulence_level * (
            c.turbulence_base
            + c.turbulence_wall * np.exp(-max(clearance, 0.0) / c.wall_scale)
            + c.turbulence_gap * np.exp(-max(gap_width - 2 * self.radius, 0.0) / c.gap_scale)
        ) + self.mg * wake
        a, sa, b, sb = self._ou_coefficients(dt)
        z = self.rng.standard_normal(15).tolist()
        s = sigma * sa
        self._turb = (a * self._turb[0] + s * z[0], a * self._turb[1] + s * z[1], a * self._turb[2] + s * z[2])
        s = c.torque_ratio * sigma * sa
        t = self._turb_t
        self._turb_t = (a * t[0] + s * z[3], a * t[1] + s * z[4], a * t[2] + s * z[5])
        s = self.mg * c.turbulence_level * c.tether_sway * tether_length * sa
        w = self._sway
        self._sway = (a * w[0] + s * z[6], a * w[1] + s * z[7], a * w[2] + s * z[8])
        vis = min(max(float(visibility), 0.0), 1.0)
        s = (c.loc_noise_base + c.loc_noise_vis * (1.0 - vis) + c.loc_noise_range * tether_length) * sb
        q = self._loc
        self._loc = (b * q[0] + s * z[9], b * q[1] + s * z[10], b * q[2] + s * z[11])
        if tether_error is not None:
            # The estimator follows the cable angle's error with its own smoothing: a
            # first-order lag of time constant loc_tau towards (1 - v) share x the error,
            # so a bias that comes and goes within a fraction of a second is smoothed out
            # and one that lasts (a hover behind a wrapped cable, out of view) goes through.
            ex, ey, ez = tether_error
            w = (1.0 - vis) * c.loc_tether_bias * (1.0 - b)
            e = self._bias
            self._bias = (b * e[0] + w * ex, b * e[1] + w * ey, b * e[2] + w * ez)
        vn = c.vel_noise
        vel_err = (0.0 + vn * z[12], 0.0 + vn * z[13], 0.0 + vn * z[14])
        k = c.tether_pull * tether_length
        ux, uy, uz = to_anchor
        u, w = self._turb, self._sway
        force = (u[0] + w[0] + k * ux, u[1] + w[1] + k * uy, u[2] + w[2] + k * uz)
        q, e = self._loc, self._bias
        return DisturbanceSample(force, self._turb_t, (q[0] + e[0], q[1] + e[1], q[2] + e[2]), vel_err, float(sigma))

    def snag_starts(self, touching: list[int], snagged, dt: float) -> list[tuple[int, float]]:
        """Touching links that catch this step (hazard ``snag_rate`` per
        link), each with its holding force [N] (exponential, mean ``snag_hold``). Whether
        a snag then matters is physics: the pinned cable pulls the UAV through the chain
        until the pull drags the link ``snag_slip`` off its pin."""
        if not touching:
            return []
        p_snag = 1.0 - np.exp(-self.cfg.snag_rate * dt)
        out = []
        for link in touching:
            if link not in snagged and self.rng.random() < p_snag:
                out.append((link, self.cfg.snag_hold * self.rng.exponential()))
        return out
