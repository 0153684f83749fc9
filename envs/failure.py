"""Failure detection with the paper's labelled reasons (Table III).

Every failure is an event of the vehicle or of the world, checked once per control step on
the true state:

=====================  ===========================================================
reason                 event
=====================  ===========================================================
``collision_railing``  the UAV body touches a railing (post or rail): a pybullet contact
``collision_wall``     the UAV touches any other structure (walls, floors, stairs,
                       landings, ceiling, the ground robot)
``near_collision``     the true clearance from the UAV's surface falls below
                       ``near_collision_margin``: the abort a safety pilot or an onboard
                       monitor would call before the contact
``loss_of_control``    the attitude tilts past ``max_tilt`` (the attitude loop has lost
                       track)
``oscillation``        the vehicle's own attitude keeps rocking: ``oscillation_swings``
                       reversals of roll or pitch, each at least
                       ``oscillation_amplitude`` from the last extreme, within
                       ``oscillation_window``
``stuck``              the state is not reached within ``sim.move_time`` +
                       ``sim.move_timeout``
``tether_contact``     an attribution, not a detector: one of the failures above that
                       happens while the cable is snagged or bent over an edge
                       (:meth:`envs.sim.StairSim._tether_bound`)
=====================  ===========================================================

Collisions are checked first (they end a flight at once). No detector reads the setpoint:
a vehicle lagging behind its reference in free air recovers and is not failed (until issue
27 a tracking error above 0.35 m for 0.4 s was an "oscillation", which failed every 120
degree turn in still air). A flight is never failed by sampling a risk formula, nor by a
timer on a snag or on cable contact.
"""

from __future__ import annotations

from collections import deque

from .config import FailureConfig

__all__ = ["FAILURE_REASONS", "FailureDetector", "SwingCounter"]

FAILURE_REASONS: tuple[str, ...] = ("collision_wall", "collision_railing", "near_collision", "loss_of_control",
                                    "oscillation", "tether_contact", "stuck")


class SwingCounter:
    """Reversals of one signal between extremes at least ``amplitude`` apart.

    A running extreme is kept in the current direction of travel; when the signal comes
    back from it by ``amplitude`` the extreme is confirmed, a swing is counted at the time
    of the reversal, and the direction flips. So small jitter never counts, and a swing's
    size is the distance between two successive confirmed extremes (peak to peak)."""

    def __init__(self, amplitude: float):
        self.amplitude = float(amplitude)
        self._lo = self._hi = None  # the range seen before the first reversal
        self._ext = 0.0  # running extreme in the current direction
        self._dir = 0  # +1 rising, -1 falling, 0 not yet known

    def update(self, x: float) -> bool:
        """Feed one sample; True when it completes a swing."""
        a = self.amplitude
        if self._dir == 0:
            # Before the first reversal: the first move of a full amplitude away from the
            # lowest or highest value seen fixes the direction; it is no swing (the start
            # is no extreme).
            lo = x if self._lo is None or x < self._lo else self._lo
            hi = x if self._hi is None or x > self._hi else self._hi
            self._lo, self._hi = lo, hi
            if x - lo >= a:
                self._dir, self._ext = 1, x
            elif hi - x >= a:
                self._dir, self._ext = -1, x
            return False
        e = self._ext
        if (x - e) * self._dir > 0:
            self._ext = x  # further in the current direction
            return False
        if abs(x - e) >= a:  # back from the extreme by a full amplitude: a swing
            self._dir, self._ext = -self._dir, x
            return True
        return False


class FailureDetector:
    """Detectors over one trial; ``update`` returns a reason or None."""

    def __init__(self, cfg: FailureConfig, move_timeout: float):
        self.cfg = cfg
        self.move_timeout = move_timeout
        """Time [s] a state may take to be reached before the flight is ``stuck``."""
        on = set(cfg.detectors)
        self._tilt_on = "loss_of_control" in on
        self._osc_on = "oscillation" in on
        self._near_on = "near_collision" in on and cfg.near_collision_margin > 0
        self.reset()

    def reset(self) -> None:
        self.time = 0.0
        self.move_time = 0.0
        self._swings: deque[float] = deque()
        self._axes = (SwingCounter(self.cfg.oscillation_amplitude), SwingCounter(self.cfg.oscillation_amplitude))

    def start_move(self) -> None:
        self.move_time = 0.0

    def update(self, dt: float, uav_contact_kinds: set[str], tilt: float, tilt_xy: tuple[float, float],
               clearance: float) -> str | None:
        """Advance by ``dt`` [s] and return the failure reason, if any.

        Parameters
        ----------
        uav_contact_kinds : set of str
            ``"railing"`` / ``"wall"`` for the scene bodies the UAV touches.
        tilt : float
            Angle [rad] between the body z axis and the world z axis.
        tilt_xy : (float, float)
            World x and y components of the body z axis (the roll/pitch lean, [-]).
        clearance : float
            True distance [m] from the UAV's surface to the nearest obstacle surface.
        """
        c = self.cfg
        self.time += dt
        if "railing" in uav_contact_kinds:
            return "collision_railing"
        if uav_contact_kinds:
            return "collision_wall"
        if self._near_on and clearance < c.near_collision_margin:
            return "near_collision"
        if self._tilt_on and tilt > c.max_tilt:
            return "loss_of_control"
        if self._osc_on:
            sx, sy = self._axes
            for swung in (sx.update(tilt_xy[0]), sy.update(tilt_xy[1])):
                if swung:
                    self._swings.append(self.time)
            w = self._swings
            while w and w[0] < self.time - c.oscillation_window:
                w.popleft()
            if len(w) >= c.oscillation_swings:
                return "oscillation"
        self.move_time += dt
        if self.move_time > self.move_timeout:
            return "stuck"
        return None
