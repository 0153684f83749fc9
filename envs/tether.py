"""Tether: a chain of rigid capsule links from the ground robot's spool to the UAV.

Links (``tether.link_length`` long, mass ``linear_density * link_length``, velocity
damping ``tether.drag`` for the air drag on the cable) are joined end to end by
``JOINT_POINT2POINT`` constraints; the last link's far end is pinned to the UAV's centre
of mass, so the cable's weight, drag and snags pull on the UAV through the solver.

Pay-out / reel-in (the spool): the first link's near end is held by a point-to-point
constraint of limited strength (``tether.spool_tension`` [N], the spool's brake) to a
world point ``w`` at distance ``e`` from the anchor, on the line towards that end (moved
with ``changeConstraint``). The spool drives the paid-out length ``n_links *
link_length + e`` towards ``slack * |UAV - anchor| + slack_extra`` at most
``reel_rate``; a pull above the brake force drags cable out regardless (the spool
slips). When ``e`` exceeds a link length a new link is born on the segment anchor -> near
end (no jump); when ``e`` runs below zero the first link is taken in and the next link is
held where it is (again no jump). The spool measures only the straight distance, so a
tether caught on an obstacle comes up short and pulls the UAV back with up to the brake
force (plus the cable's weight and drag).

Links collide with the scene only (not with each other or the UAV). Contacts are read
from pybullet contact points (:meth:`Tether.contacts`), once per control step.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from .config import TetherConfig
from .scene import GROUP_ENV, GROUP_TETHER

__all__ = ["Tether"]


def _quat_z_to(d: np.ndarray) -> list[float]:
    """Quaternion rotating the local z axis onto direction ``d``."""
    d = d / max(np.linalg.norm(d), 1e-12)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -0.999999:
        return [1.0, 0.0, 0.0, 0.0]
    axis = np.cross(z, d)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return (q / np.linalg.norm(q)).tolist()


class Tether:
    """The tether chain in pybullet client ``client``.

    Parameters
    ----------
    cfg : TetherConfig
    client : int
    anchor : (3,) array
        Spool exit [m].
    uav_body : int
        pybullet id of the UAV.
    uav_pos : (3,) array
        UAV position at creation; the chain is laid straight from the anchor.
    visual : bool
        Give the links a visual shape (for rendering).
    """

    def __init__(self, cfg: TetherConfig, client: int, anchor, uav_body: int, uav_pos, visual: bool = True):
        self.cfg = cfg
        self.client = client
        self.anchor = np.asarray(anchor, float)
        self._anchor = tuple(self.anchor.tolist())
        self.uav = uav_body
        L = cfg.link_length
        self.half = L / 2
        self.mass = cfg.linear_density * L
        self._col = p.createCollisionShape(
            p.GEOM_CAPSULE, radius=cfg.link_radius, height=max(L - 2 * cfg.link_radius, 1e-3), physicsClientId=client
        )
        # A visual shape only where something renders: pybullet's createMultiBody takes
        # twice as long with one (~0.8 vs ~0.4 ms a link), and visuals do not touch physics.
        self._vis = p.createVisualShape(
            p.GEOM_CAPSULE, radius=cfg.link_radius, length=max(L - 2 * cfg.link_radius, 1e-3),
            rgbaColor=[0.95, 0.8, 0.1, 1], physicsClientId=client,
        ) if visual else -1
        self.links: list[int] = []  # from the anchor (index 0) to the UAV
        self.joints: list[int] = []  # joints[i] joins links[i] (far end) and links[i+1] (near end)
        self.snags: dict[int, int] = {}  # link body -> pin constraint
        self.pins: dict[int, np.ndarray] = {}  # link body -> where it caught [m]
        uav_pos = np.asarray(uav_pos, float)
        dist = float(np.linalg.norm(uav_pos - self.anchor))
        # Lay the chain straight and exactly as long as the anchor-UAV distance (the spool
        # then pays out the slack); a compressed chain would spring apart.
        n = max(1, min(cfg.max_links, int(dist // L)))
        self.e = float(np.clip(dist - n * L, 0.0, L))
        u = (uav_pos - self.anchor) / max(dist, 1e-9)
        w = self.anchor + self.e * u
        span = uav_pos - w
        seg = span / n
        for i in range(n):
            centre = w + (i + 0.5) * seg
            self.links.append(self._new_link(centre, u if np.linalg.norm(seg) < 1e-9 else seg))
        for i in range(n - 1):
            self.joints.append(self._join(self.links[i], self.links[i + 1]))
        self.anchor_joint = p.createConstraint(
            self.links[0], -1, -1, -1, p.JOINT_POINT2POINT, [0, 0, 0], [0, 0, -self.half], w.tolist(),
            physicsClientId=client,
        )
        p.changeConstraint(self.anchor_joint, maxForce=cfg.spool_tension, physicsClientId=client)
        self.uav_joint = p.createConstraint(
            self.links[-1], -1, uav_body, -1, p.JOINT_POINT2POINT, [0, 0, 0], [0, 0, self.half], [0, 0, 0],
            physicsClientId=client,
        )
        self.w = w

    # -- construction helpers -------------------------------------------------------------------
    def target_length(self, straight: float) -> float:
        return self.cfg.slack * straight + self.cfg.slack_extra

    def _new_link(self, centre, direction) -> int:
        body = p.createMultiBody(
            baseMass=self.mass, baseCollisionShapeIndex=self._col, baseVisualShapeIndex=self._vis,
            basePosition=list(map(float, centre)), baseOrientation=_quat_z_to(np.asarray(direction, float)),
            physicsClientId=self.client,
        )
        p.changeDynamics(
            body, -1, linearDamping=self.cfg.drag, angularDamping=0.3, lateralFriction=self.cfg.friction,
            physicsClientId=self.client,
        )
        p.setCollisionFilterGroupMask(body, -1, GROUP_TETHER, GROUP_ENV, physicsClientId=self.client)
        return body

    def _join(self, near: int, far: int) -> int:
        """Constraint from ``near``'s far end (+z) to ``far``'s near end (-z)."""
        return p.createConstraint(
            near, -1, far, -1, p.JOINT_POINT2POINT, [0, 0, 0], [0, 0, self.half], [0, 0, -self.half],
            physicsClientId=self.client,
        )

    def _end(self, body: int, sign: float) -> np.ndarray:
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        m = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        return np.asarray(pos) + sign * self.half * m[:, 2]

    # -- spool ------------------------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Paid-out length [m]: links + spool segment."""
        return len(self.links) * self.cfg.link_length + self.e

    def update(self, uav_pos, dt: float, straight: float | None = None) -> None:
        """Pay out / reel in towards the target length (call once per control step).

        ``uav_pos`` [m], world; ``straight`` [m]: its distance from the anchor, if the caller
        has it (the same number this would compute). Element-wise arithmetic on floats; the
        lengths are numpy dot products (BLAS fuses their multiply-adds; floats would not
        reproduce them)."""
        L = self.cfg.link_length
        ax, ay, az = self._anchor
        pos, quat = p.getBasePositionAndOrientation(self.links[0], physicsClientId=self.client)
        m = p.getMatrixFromQuaternion(quat)
        k = -1.0 * self.half
        near = (pos[0] + k * m[2], pos[1] + k * m[5], pos[2] + k * m[8])
        d = np.array((near[0] - ax, near[1] - ay, near[2] - az))
        e_actual = math.sqrt(float(d @ d))
        ux, uy, uz = d.tolist()
        u = (ux / e_actual, uy / e_actual, uz / e_actual) if e_actual > 1e-6 else (0.0, 0.0, 1.0)
        if straight is None:
            px, py, pz = uav_pos
            dv = np.array((px - ax, py - ay, pz - az))
            straight = math.sqrt(float(dv @ dv))
        want = self.target_length(straight) - len(self.links) * L
        rate = self.cfg.reel_rate * dt
        self.e = min(max(float(want), e_actual - rate), e_actual + rate)
        # A new link is born when the spool wants more than a link out, or when a pull has
        # dragged the held end a quarter link beyond (the brake slips). Not merely at
        # e_actual > L: right after a reel-in the next link's near end sits about a link
        # from the anchor, and paying it straight back out would stall the reel-in.
        if (self.e > L or e_actual > 1.25 * L) and len(self.links) < self.cfg.max_links:
            self._pay_out_link(np.array(near), np.array(u), max(self.e, e_actual) - L)
            return
        if self.e < 0 and len(self.links) > 1:
            self._reel_in_link()
            return
        self.e = e = min(max(self.e, 0.0), L)
        w = [ax + e * u[0], ay + e * u[1], az + e * u[2]]
        self.w = np.array(w)
        p.changeConstraint(
            self.anchor_joint, jointChildPivot=w, maxForce=self.cfg.spool_tension, physicsClientId=self.client,
        )

    def _pay_out_link(self, near: np.ndarray, u: np.ndarray, e_new: float) -> None:
        first = self.links[0]
        start = self.anchor + e_new * u
        body = self._new_link(0.5 * (start + near), near - start)
        p.removeConstraint(self.anchor_joint, physicsClientId=self.client)
        self.joints.insert(0, self._join(body, first))
        self.links.insert(0, body)
        self.e = e_new
        self.w = start
        self.anchor_joint = p.createConstraint(
            body, -1, -1, -1, p.JOINT_POINT2POINT, [0, 0, 0], [0, 0, -self.half], start.tolist(),
            physicsClientId=self.client,
        )
        p.changeConstraint(self.anchor_joint, maxForce=self.cfg.spool_tension, physicsClientId=self.client)

    def _reel_in_link(self) -> None:
        L = self.cfg.link_length
        first = self.links.pop(0)
        p.removeConstraint(self.joints.pop(0), physicsClientId=self.client)
        p.removeConstraint(self.anchor_joint, physicsClientId=self.client)
        if first in self.snags:
            self.release(first)
        p.removeBody(first, physicsClientId=self.client)
        nxt = self.links[0]
        near_end = self._end(nxt, -1.0)
        self.e = float(np.clip(np.linalg.norm(near_end - self.anchor), 0.0, L))
        self.w = near_end
        self.anchor_joint = p.createConstraint(
            nxt, -1, -1, -1, p.JOINT_POINT2POINT, [0, 0, 0], [0, 0, -self.half], near_end.tolist(),
            physicsClientId=self.client,
        )
        p.changeConstraint(self.anchor_joint, maxForce=self.cfg.spool_tension, physicsClientId=self.client)

    # -- contacts and snags ----------------------------------------------------------------------
    def contacts(self, contact_points, env_bodies) -> list[int]:
        """Tether links touching the scene, from one ``getContactPoints()`` list."""
        ids = set(self.links)
        touching = []
        for cp in contact_points:
            a, b = cp[1], cp[2]
            if a in ids and b in env_bodies:
                touching.append(a)
            elif b in ids and a in env_bodies:
                touching.append(b)
        return sorted(set(touching), key=self.links.index)

    def snag(self, link: int, max_force: float | None = None) -> None:
        """Pin ``link`` where it is (caught on a railing edge or a wall fixture), holding
        with at most ``max_force`` [N] (None: rigidly)."""
        if link in self.snags or link not in self.links:
            return
        pos, _ = p.getBasePositionAndOrientation(link, physicsClientId=self.client)
        cid = p.createConstraint(
            link, -1, -1, -1, p.JOINT_POINT2POINT, [0, 0, 0], [0, 0, 0], list(pos), physicsClientId=self.client
        )
        if max_force is not None:
            p.changeConstraint(cid, maxForce=float(max_force), physicsClientId=self.client)
        self.snags[link] = cid
        self.pins[link] = np.asarray(pos, float)

    def release(self, link: int) -> None:
        cid = self.snags.pop(link, None)
        self.pins.pop(link, None)
        if cid is not None:
            p.removeConstraint(cid, physicsClientId=self.client)

    def slipped(self, distance: float) -> list[int]:
        """Snagged links dragged more than ``distance`` [m] from where they caught: the pull
        beat the snag's holding force and the cable slid off the edge."""
        out = []
        for link, pin in self.pins.items():
            pos, _ = p.getBasePositionAndOrientation(link, physicsClientId=self.client)
            d = np.asarray(pos) - pin
            if float(d @ d) > distance * distance:
                out.append(link)
        return out

    def angle_estimate(self) -> np.ndarray:
        """Where the tether-angle localisation puts the UAV [m], world: the anchor plus the
        cable's exit direction (anchor -> far end of the first link) times the straight
        distance the spool's rule implies, ``(paid-out - slack_extra) / slack``. It assumes
        a straight cable: sag and a bend over an edge (the exit points at the edge, and the
        paid-out length is longer than the straight distance) make it wrong, by what the
        simulated cable's shape says."""
        far = self._end(self.links[0], 1.0)
        d = far - self.anchor
        n = math.sqrt(float(d @ d))
        u = d / n if n > 1e-9 else np.array([0.0, 0.0, -1.0])
        straight = max(self.length - self.cfg.slack_extra, 0.0) / self.cfg.slack
        return self.anchor + straight * u

    def uav_pull(self) -> np.ndarray:
        """Constraint force [N] of the UAV joint (the tether's pull, as the solver applied it)."""
        return np.asarray(p.getConstraintState(self.uav_joint, physicsClientId=self.client)[:3])

    def positions(self) -> np.ndarray:
        return np.array([p.getBasePositionAndOrientation(b, physicsClientId=self.client)[0] for b in self.links])

    def deflection(self, uav_pos) -> float:
        """Largest distance [m] of a link from the straight line anchor -> UAV."""
        a = self.anchor
        d = np.asarray(uav_pos) - a
        n = float(d @ d)
        pts = self.positions() - a
        if n < 1e-9:
            return float(np.linalg.norm(pts, axis=1).max())
        t = np.clip(pts @ d / n, 0, 1)
        return float(np.linalg.norm(pts - t[:, None] * d, axis=1).max())
