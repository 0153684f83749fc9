"""Failure detection with the paper's labelled reasons (Table III).

Checked once per control step from pybullet contact points and tracking errors:

=====================  ===========================================================
reason                 condition
=====================  ===========================================================
``collision_railing``  the UAV body touches a railing (post or rail)
``collision_wall``     the UAV touches any other structure (walls, floors, stairs,
                       landings, ceiling, the ground robot)
``tether_contact``     an attribution, not a detector: one of the failures below or
                       above that happens while the cable is snagged or bent over an
                       edge (:meth:`envs.sim.StairSim._tether_bound`)
``oscillation``        tilt above ``max_tilt`` or tracking error above
                       ``max_tracking_error`` for ``oscillation_time`` in a row
``stuck``              the state is not reached within ``sim.move_time`` +
                       ``sim.move_timeout``
=====================  ===========================================================

Collisions are checked first (they end a flight at once); a flight is never failed by
sampling a risk formula, and never by a timer on a snag or on cable contact: a snag or a
long contact fails a flight only through what it does to the UAV (collision, tilt /
tracking error, stuck), and the simulator then labels such a failure ``tether_contact``
when, at that moment, the cable is snagged or bent over an edge.
"""

from __future__ import annotations

from .config import FailureConfig

__all__ = ["FAILURE_REASONS", "FailureDetector"]

FAILURE_REASONS: tuple[str, ...] = ("collision_wall", "collision_railing", "oscillation", "tether_contact", "stuck")


class FailureDetector:
    """Timers over one trial; ``update`` returns a reason or None."""

    def __init__(self, cfg: FailureConfig, move_timeout: float):
        self.cfg = cfg
        self.move_timeout = move_timeout
        """Time [s] a state may take to be reached before the flight is ``stuck``."""
        self.reset()

    def reset(self) -> None:
        self.bad_time = 0.0
        self.move_time = 0.0

    def start_move(self) -> None:
        self.move_time = 0.0

    def update(self, dt: float, uav_contact_kinds: set[str], tilt: float, tracking_error: float) -> str | None:
        """Advance the timers by ``dt`` [s] and return the failure reason, if any.

        ``uav_contact_kinds``: ``"railing"`` / ``"wall"`` for the scene bodies the UAV
        touches; ``tilt`` [rad]; ``tracking_error`` [m], true position to the setpoint."""
        c = self.cfg
        if "railing" in uav_contact_kinds:
            return "collision_railing"
        if uav_contact_kinds:
            return "collision_wall"
        bad = tilt > c.max_tilt or tracking_error > c.max_tracking_error
        self.bad_time = self.bad_time + dt if bad else 0.0
        if self.bad_time >= c.oscillation_time:
            return "oscillation"
        self.move_time += dt
        if self.move_time > self.move_timeout:
            return "stuck"
        return None
