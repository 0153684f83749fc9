"""Failure detection with the paper's labelled reasons (Table III).

Checked once per control step from pybullet contact points and tracking errors:

=====================  ===========================================================
reason                 condition
=====================  ===========================================================
``collision_railing``  the UAV body touches a railing (post or rail)
``collision_wall``     the UAV touches any other structure (walls, floors, stairs,
                       landings, ceiling, the ground robot)
``tether_contact``     a tether snag has held for ``lost_localisation_time`` or the
                       tether has touched obstacles for ``contact_time`` without a
                       break: localisation (camera + tether angle) is lost
``oscillation``        tilt above ``max_tilt`` or tracking error above
                       ``max_tracking_error`` for ``oscillation_time`` in a row
``stuck``              the state is not finished within ``sim.move_timeout``
=====================  ===========================================================

Collisions are checked first (they end a flight at once); a flight is never failed by
sampling a risk formula.

With ``sim.flight: continuous`` the two ``tether_contact`` timers are off
(``timers=False``): a snag or a long contact fails a flight only through what it does to
the UAV (collision, tilt / tracking error, stuck), and the simulator then relabels such a
failure ``tether_contact`` when, at that moment, the cable is snagged or bent over an edge
(:meth:`envs.sim.StairSim._tether_bound`).
"""

from __future__ import annotations

from .config import FailureConfig

__all__ = ["FAILURE_REASONS", "FailureDetector"]

FAILURE_REASONS: tuple[str, ...] = ("collision_wall", "collision_railing", "oscillation", "tether_contact", "stuck")


class FailureDetector:
    """Timers over one trial; ``update`` returns a reason or None."""

    def __init__(self, cfg: FailureConfig, move_timeout: float, timers: bool = True):
        self.cfg = cfg
        self.move_timeout = move_timeout
        self.timers = timers  # the snag / contact timers of ``sim.flight: stop``
        self.reset()

    def reset(self) -> None:
        self.bad_time = 0.0
        self.snag_time = 0.0
        self.contact_time = 0.0
        self.move_time = 0.0

    def start_move(self) -> None:
        self.move_time = 0.0

    def update(self, dt: float, uav_contact_kinds: set[str], tilt: float, tracking_error: float,
               snagged: bool, tether_touching: bool) -> str | None:
        """Advance the timers by ``dt`` and return the failure reason, if any."""
        c = self.cfg
        if "railing" in uav_contact_kinds:
            return "collision_railing"
        if uav_contact_kinds:
            return "collision_wall"
        self.snag_time = self.snag_time + dt if snagged else 0.0
        self.contact_time = self.contact_time + dt if tether_touching else 0.0
        if self.timers and (self.snag_time >= c.lost_localisation_time or self.contact_time >= c.contact_time):
            return "tether_contact"
        bad = tilt > c.max_tilt or tracking_error > c.max_tracking_error
        self.bad_time = self.bad_time + dt if bad else 0.0
        if self.bad_time >= c.oscillation_time:
            return "oscillation"
        self.move_time += dt
        if self.move_time > self.move_timeout:
            return "stuck"
        return None
