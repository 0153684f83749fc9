"""One tethered-UAV flight in pybullet: scene + quadrotor + controller + tether +
disturbances + failure detector, stepped at ``physics_hz`` with control at ``control_hz``.

``StairSim`` owns one pybullet DIRECT (or GUI) client; several live in one process. The
static scene is built once per client; each trial removes the previous UAV, cable and
constraints and builds them afresh, so a trial depends only on its seed (the records are
the same as with ``p.resetSimulation`` and a full rebuild: docs/simulator.md, Speed). Contacts and ray casts are read once per control step (not per physics
step): at 48 Hz and < 1 m/s the UAV moves < 2 cm between checks, and the contact
manifold persists across steps, so no collision is missed.

How a path is flown: one trajectory through the cell centres
(:class:`envs.flight.LegReference`). Every move takes ``move_time``, a state is reached
when the estimated position passes within ``acceptance_radius`` of its centre, and the
velocity carries over into the next move; only the last state (``fly_to(..., final=True)``)
is held until settled (true position within ``reach_tolerance``, slower than
``settle_speed``). Snags pin a link with a limited holding force and let go when the cable
slides off; the localisation sees the tether-angle estimate of the simulated cable.
The vehicle sheds its wash along the way (:mod:`envs.wake`) and is buffeted where it meets
it again. Failures are events (:mod:`envs.failure`): collision, near-collision abort, loss of
control (tilt; a sustained oscillation when that detector is on), stuck; ``tether_contact`` is an
attribution (:meth:`StairSim._tether_bound`). Nothing here reads a turn angle or a move
length, and nothing reads the distance to the setpoint.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pybullet as p

from .config import StairConfig
from .controller import CascadedPID
from .disturbances import Disturbances
from .failure import FailureDetector
from .flight import LegReference
from .scene import GROUP_CLUTTER, GROUP_ENV, KIND_RAILING, Scene, build_bodies
from .tether import Tether
from .uav import Quadrotor
from .wake import Wake

__all__ = ["StairSim", "MoveResult", "RAY_DIRECTIONS"]

_d = [np.eye(3)[i] * s for i in range(3) for s in (1.0, -1.0)]
_d += [np.array([sx, sy, sz]) / np.sqrt(3) for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)]
RAY_DIRECTIONS: np.ndarray = np.array(_d)
"""(14, 3) unit directions of the UAV's range rays: +-x, +-y, +-z, then the 8 diagonals."""
RAY_RANGE = 2.0
_RAY_VECTORS = RAY_RANGE * RAY_DIRECTIONS
_RAY_LIST = [tuple(v) for v in _RAY_VECTORS.tolist()]
_CAMERA_OFFSETS = np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
"""(7, 3) camera ray targets on the UAV, in units of its radius: centre, then +-x, +-y, +-z."""
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
_OPPOSITE_PAIRS = [(0, 1), (2, 3), (4, 5)] + [(6 + i, 13 - i) for i in range(4)]
"""Ray index pairs of opposite directions (the gap is the narrowest pair's sum)."""


@dataclass
class MoveResult:
    reason: str | None
    """Failure reason, or None when the state was finished."""
    time: float
    """Simulated time [s] of the move."""
    contact_time: float = 0.0
    """Simulated time [s] of the move with a tether link touching the scene."""
    link_seconds: float = 0.0
    """Cable exposure of the move [link s]: the number of tether links touching the scene,
    integrated over the move's time. Snags catch per touching link per second
    (``disturbances.snag_rate``), so this, not ``contact_time``, is what their hazard scales
    with. A diagnostic like ``contact_time``: nothing reads it back into the physics."""


class StairSim:
    """Physics of one tethered UAV in one scene.

    Parameters
    ----------
    cfg : StairConfig
    scene : Scene, optional
        Shared geometry (built from ``cfg`` if omitted).
    gui : bool
        Connect with p.GUI (needs a display) instead of p.DIRECT.
    visual : bool
        Also build visual shapes of the scene (for rendering; slower resets).
    """

    def __init__(self, cfg: StairConfig, scene: Scene | None = None, gui: bool = False, visual: bool = False):
        self.cfg = cfg
        self.scene = scene if scene is not None else Scene(cfg)
        self.visual = visual or gui
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        self.n_sub = cfg.sim.physics_hz // cfg.sim.control_hz
        if self.n_sub * cfg.sim.control_hz != cfg.sim.physics_hz:
            raise ValueError("sim.control_hz must divide sim.physics_hz")
        self.dt_ctrl = 1.0 / cfg.sim.control_hz
        self._camera_targets = _CAMERA_OFFSETS * cfg.uav.radius
        self._camera_list = [tuple(v) for v in self._camera_targets.tolist()]
        self._camera_from = [self.scene.camera.tolist()] * len(self._camera_list)
        self._anchor = tuple(self.scene.anchor.tolist())
        self.physics_steps = 0
        self.time = 0.0
        self.contact_time = 0.0  # [s] with a tether link touching the scene, since reset
        self.link_seconds = 0.0  # [link s] touching links integrated over time, since reset
        self.uav: Quadrotor | None = None
        self.tether: Tether | None = None
        self._scene_ids: set[int] | None = None  # the static scene's bodies, once built

    # -- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        if self.client is not None and self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                pass
        self.client = -1

    def reset(self, start_cell, rng: np.random.Generator) -> str | None:
        """Put a fresh UAV and cable at ``start_cell`` (the static scene is built on the first
        call and kept); hold there for ``sim.start_hold`` (finishing state 0). Returns a
        failure reason or None."""
        cfg, c = self.cfg, self.client
        if self._scene_ids is not None:
            for i in reversed(range(p.getNumConstraints(physicsClientId=c))):
                p.removeConstraint(p.getConstraintUniqueId(i, physicsClientId=c), physicsClientId=c)
            ids = [p.getBodyUniqueId(i, physicsClientId=c) for i in range(p.getNumBodies(physicsClientId=c))]
            for b in ids:
                if b not in self._scene_ids:
                    p.removeBody(b, physicsClientId=c)
        else:
            p.resetSimulation(physicsClientId=c)
            p.setGravity(0, 0, -9.81, physicsClientId=c)
            p.setTimeStep(self.n_sub * (1.0 / cfg.sim.physics_hz), physicsClientId=c)
            p.setPhysicsEngineParameter(
                numSolverIterations=cfg.sim.solver_iterations, deterministicOverlappingPairs=1, numSubSteps=self.n_sub, physicsClientId=c
            )
            self.bodies = build_bodies(self.scene, c, visual=self.visual, clutter_margin=cfg.disturbances.rail_clutter)
            self._scene_ids = {p.getBodyUniqueId(i, physicsClientId=c) for i in range(p.getNumBodies(physicsClientId=c))}
        self.env_ids = set(self.bodies.kind_of)
        self.railing_ids = set(self.bodies.by_kind.get(KIND_RAILING, []))
        start = self.scene.cell_centre(start_cell)
        self.uav = Quadrotor(cfg.uav, c, start)
        self.tether = (
            Tether(cfg.tether, c, self.scene.anchor, self.uav.body, start, visual=self.visual)
            if cfg.tether.enabled else None
        )
        self.ctrl = CascadedPID(cfg.controller, cfg.uav, self.dt_ctrl)
        self.dist = Disturbances(cfg.disturbances, cfg.uav.mass, cfg.uav.radius, rng)
        self.detector = FailureDetector(cfg.failure, cfg.sim.move_timeout + cfg.sim.move_time)
        self.ref = LegReference(cfg.sim.move_time, cfg.sim.reference_tau, start, cfg.sim.reference_max_accel)
        self.wake = Wake(cfg.wake, self.dt_ctrl, cfg.uav.mass * 9.81)
        self._thrust = cfg.uav.mass * 9.81  # the rotors' thrust [N] (last command; hover at first)
        self._z_cmd = (0.0, 0.0, 1.0)  # the attitude (body z axis) last commanded
        self.tether_error = np.zeros(3)
        # The tracker's fixes, oldest first: the controller sees the one loc_latency old.
        self._fixes: deque = deque(maxlen=int(round(cfg.disturbances.loc_latency * cfg.sim.control_hz)) + 1)
        self.time = 0.0
        self.contact_time = 0.0
        self.link_seconds = 0.0
        self.target = start.copy()
        self.n_contacts = 0
        self._ranges = [RAY_RANGE] * len(RAY_DIRECTIONS)
        self.state = self.uav.state()
        self._est = self.state.xyz, self.state.vxyz
        # Let the chain settle with the UAV held (no disturbances), then hover at s_0.
        for _ in range(int(0.25 * cfg.sim.control_hz)):
            p.resetBasePositionAndOrientation(self.uav.body, start.tolist(), [0, 0, 0, 1], physicsClientId=c)
            p.resetBaseVelocity(self.uav.body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
            if self.tether is not None:
                self.tether.update(start, self.dt_ctrl)
            p.stepSimulation(physicsClientId=c)
        self.physics_steps = 0
        self.detector.start_move()
        return self._hover(start, cfg.sim.start_hold)

    @property
    def est_pos(self) -> np.ndarray:
        """The controller's position estimate [m], world (truth + localisation error, delayed)."""
        return np.array(self._est[0])

    @property
    def est_vel(self) -> np.ndarray:
        """The controller's velocity estimate [m/s], world."""
        return np.array(self._est[1])

    @property
    def ranges(self) -> np.ndarray:
        """(14,) range-ray distances [m] of the last control step (RAY_DIRECTIONS; RAY_RANGE: no hit)."""
        return np.array(self._ranges)

    # -- moves ----------------------------------------------------------------------------------
    def fly_to(self, cell, final: bool = True) -> MoveResult:
        """Fly from the current target state to ``cell`` (any cell, viable or not).

        ``final``: the path ends at ``cell``, so it is held until settled; otherwise the
        move ends when the estimated position passes within ``acceptance_radius`` of the
        cell centre, at speed."""
        goal = self.scene.cell_centre(cell)
        goal_xyz = tuple(goal.tolist())
        self.ref.start_leg(self.target, goal)
        self.target = goal
        self.detector.start_move()
        t0, c0, l0 = self.time, self.contact_time, self.link_seconds
        sc = self.cfg.sim
        r2 = sc.acceptance_radius**2
        while True:
            ref_pos, ref_vel, ref_acc = self.ref.step(self.dt_ctrl)
            reason = self._control_step(ref_pos, ref_vel, ref_acc)
            if reason is not None:
                break
            if final:
                st = self.state
                if (self.ref.parked and np.linalg.norm(st.pos - goal) < sc.reach_tolerance
                        and np.linalg.norm(st.vel) < sc.settle_speed):
                    break
            else:
                (ex, ey, ez), (gx, gy, gz) = self._est[0], goal_xyz
                d = np.array((ex - gx, ey - gy, ez - gz))
                if float(d @ d) < r2:
                    break
        return MoveResult(reason, self.time - t0, self.contact_time - c0, self.link_seconds - l0)

    def _hover(self, b: np.ndarray, duration: float) -> str | None:
        """Hold the setpoint at ``b`` for ``duration`` [s] (the hover at s_0)."""
        t = 0.0
        b, zero = tuple(np.asarray(b, float).tolist()), (0.0, 0.0, 0.0)
        while t < duration:
            reason = self._control_step(b, zero, zero)
            if reason is not None:
                return reason
            t += self.dt_ctrl
        return None

    # -- one control step ----------------------------------------------------------------------
    def _sense(self, pos: tuple[float, float, float]) -> tuple[float, float, float]:
        """Clearance [m], narrowest gap [m] and camera visibility [0, 1] (share of 7 rays from
        the camera to the UAV centre and +-radius along each axis) from the real scene, at
        the true position ``pos`` [m]. Sets :attr:`ranges`."""
        x, y, z = pos
        here = [x, y, z]
        hits = p.rayTestBatch([here] * len(_RAY_LIST), [[x + a, y + b, z + c] for a, b, c in _RAY_LIST],
                              collisionFilterMask=GROUP_ENV, physicsClientId=self.client)
        r = [(h[2] if h[0] >= 0 else 1.0) * RAY_RANGE for h in hits]
        self._ranges = r
        # Camera -> UAV: walls occlude, and so do railings grown by the tracker's clutter margin.
        hits = p.rayTestBatch(self._camera_from, [[x + a, y + b, z + c] for a, b, c in self._camera_list],
                              collisionFilterMask=GROUP_ENV | GROUP_CLUTTER, physicsClientId=self.client)
        visibility = len([h for h in hits if h[0] < 0 or h[2] >= 0.999]) / len(hits)
        # the narrowest of the 7 opposite-ray pairs (_OPPOSITE_PAIRS), written out
        gap = min(r[0] + r[1], r[2] + r[3], r[4] + r[5], r[6] + r[13], r[7] + r[12], r[8] + r[11], r[9] + r[10])
        clearance = self.scene.clearance(pos) - self.cfg.uav.radius
        return clearance, gap, visibility

    def _control_step(self, ref_pos, ref_vel, ref_acc) -> str | None:
        """One control period: sense, disturb, control, step the physics, detect failures.

        Element-wise 3-vector arithmetic runs on Python floats (bit-identical to arrays and
        several times cheaper at this size); dot products stay numpy calls (BLAS fuses their
        multiply-adds, which floats would not reproduce)."""
        c = self.client
        st = self.uav.state()
        self.state = st
        pos = st.xyz
        clearance, gap, vis = self._sense(pos)
        teth = self.tether
        touching: list[int] = []
        contacts = p.getContactPoints(physicsClientId=c)
        uav_kinds: set[str] = set()
        uav = self.uav.body
        for cp in contacts:
            a, b = cp[1], cp[2]
            if a == uav or b == uav:
                other = b if a == uav else a
                if other in self.env_ids:
                    uav_kinds.add("railing" if other in self.railing_ids else "wall")
        if teth is not None:
            touching = teth.contacts(contacts, self.env_ids) if contacts else []
            if teth.pins:
                for link in teth.slipped(self.cfg.disturbances.snag_slip):
                    teth.release(link)
            if touching:  # no touching link, no snag draw
                for link, hold in self.dist.snag_starts(touching, teth.snags, self.dt_ctrl):
                    teth.snag(link, max_force=hold)
            # Read only where it matters: the bias is (1 - vis) x this, the attribution needs
            # it only while the cable touches the scene.
            if vis < 1.0 or touching:
                self.tether_error = teth.angle_estimate() - st.pos
            else:
                self.tether_error = _ZERO3
        self.n_contacts = len(touching)
        if touching:
            self.contact_time += self.dt_ctrl
            self.link_seconds += self.n_contacts * self.dt_ctrl
        ax, ay, az = self._anchor
        ux, uy, uz = ax - pos[0], ay - pos[1], az - pos[2]
        to_anchor = np.array((ux, uy, uz))
        straight = math.sqrt(float(to_anchor @ to_anchor))  # = |UAV - anchor| bit for bit (a - b = -(b - a))
        n = max(straight, 1e-9)
        tl = teth.length if teth is not None else 0.0
        wake = self.wake.thrust_fraction(self.wake.step(self.time, pos, self._thrust, clearance)) if self.wake.active else 0.0
        dist = self.dist.step(self.dt_ctrl, clearance, gap, vis, tl, (ux / n, uy / n, uz / n),
                              tether_error=self.tether_error.tolist() if teth is not None else None, wake=wake)
        self._fixes.append(pos)
        (fx, fy, fz), (lx, ly, lz) = self._fixes[0], dist.loc_error
        est_pos = (fx + lx, fy + ly, fz + lz)
        (vx, vy, vz), (wx, wy, wz) = st.vxyz, dist.vel_error
        est_vel = (vx + wx, vy + wy, vz + wz)
        self._est = est_pos, est_vel
        out = self.ctrl.compute(est_pos, est_vel, st.rot, st.omega_body, ref_pos, ref_vel, ref_acc)
        self.uav.set_command(out.thrust, out.torque, st, dist.force, dist.torque)
        self._thrust = out.thrust
        if teth is not None:
            teth.update(pos, self.dt_ctrl, straight)
        self.uav.apply()
        p.stepSimulation(physicsClientId=c)
        self.physics_steps += self.n_sub
        self.time += self.dt_ctrl
        snagged = bool(teth is not None and teth.snags)
        # Roll and pitch (the world x, y of the body z axis) against what the controller had
        # commanded for this state: what rocks here the controller did not ask for.
        rot, (zx, zy, _) = st.rot, self._z_cmd
        lean = (float(rot[0, 2]) - zx, float(rot[1, 2]) - zy)
        self._z_cmd = out.z_cmd
        reason = self.detector.update(self.dt_ctrl, uav_kinds, st.tilt, lean, clearance)
        if reason is not None and self._tether_bound(snagged, bool(touching)):
            reason = "tether_contact"
        return reason

    def _tether_bound(self, snagged: bool, touching: bool) -> bool:
        """Attribution of a failure to the tether: at the moment of
        failure a link is snagged, or the cable touches the scene and is bent over it so
        that the tether-angle estimate is more than ``failure.bend_error`` off the true
        position. Decided from the physical state; it changes the label, not the outcome."""
        if snagged:
            return True
        e = self.tether_error
        return touching and float(e @ e) > self.cfg.failure.bend_error**2
