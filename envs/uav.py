"""Quadrotor rigid body in pybullet, driven by collective thrust and body torques.

The airframe is one base body: a sphere of ``uav.radius`` for collisions (rotor guards;
the planning grid is inflated by the same radius) with a flat cross as its visual, and
the configured mass and principal inertia. Rotor dynamics are not modelled: the
controller's thrust and torques are applied directly, every physics step, with
``applyExternalForce`` / ``applyExternalTorque`` in WORLD_FRAME, once per control step
(forces at the centre of mass; pybullet clears external forces after each
``stepSimulation``, which runs the control period's physics steps as ``numSubSteps``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from .config import UAVConfig
from .controller import quat_to_matrix
from .scene import GROUP_ENV, GROUP_UAV

__all__ = ["Quadrotor", "UAVState"]


@dataclass
class UAVState:
    pos: np.ndarray
    """Position [m], world."""
    vel: np.ndarray
    """Velocity [m/s], world."""
    rot: np.ndarray
    """Attitude (3x3, body -> world)."""
    omega_body: np.ndarray
    """Angular velocity [rad/s], body frame."""
    xyz: tuple[float, float, float] | None = None
    """``pos`` as three floats (what the simulator's float arithmetic reads)."""
    vxyz: tuple[float, float, float] | None = None
    """``vel`` as three floats."""

    @property
    def tilt(self) -> float:
        """Angle [rad] between the body z axis and the world z axis."""
        return math.acos(min(max(float(self.rot[2, 2]), -1.0), 1.0))


class Quadrotor:
    """A quadrotor body in the pybullet client ``client``."""

    def __init__(self, cfg: UAVConfig, client: int, position):
        self.cfg = cfg
        self.client = client
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=cfg.radius, physicsClientId=client)
        r = cfg.radius
        vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_BOX, p.GEOM_BOX, p.GEOM_BOX],
            halfExtents=[[r, 0.012, 0.01], [0.012, r, 0.01], [0.04, 0.04, 0.025]],
            rgbaColors=[[0.1, 0.1, 0.1, 1], [0.1, 0.1, 0.1, 1], [0.9, 0.1, 0.1, 1]],
            visualFramePositions=[[0, 0, 0]] * 3,
            physicsClientId=client,
        )
        self.body = p.createMultiBody(
            baseMass=cfg.mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
            basePosition=list(map(float, position)), physicsClientId=client,
        )
        p.changeDynamics(
            self.body, -1, localInertiaDiagonal=list(cfg.inertia), linearDamping=0.0, angularDamping=0.0,
            lateralFriction=0.5, restitution=0.1, physicsClientId=client,
        )
        p.setCollisionFilterGroupMask(self.body, -1, GROUP_UAV, GROUP_ENV, physicsClientId=client)
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        self._at = list(map(float, position))

    def state(self) -> UAVState:
        pos, quat = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        vel, omega = p.getBaseVelocity(self.body, physicsClientId=self.client)
        rot = quat_to_matrix(quat)
        return UAVState(np.array(pos), np.array(vel), rot, rot.T @ np.array(omega), pos, vel)

    def set_command(self, thrust: float, torque_body, state: UAVState, ext_force=None, ext_torque=None) -> None:
        """Hold thrust/torques (plus external disturbance force/torque, world) until the next call.

        The force is element-wise arithmetic on floats (the same operations as on arrays);
        the body-to-world rotation of the torque stays a numpy product (BLAS)."""
        vel = state.vxyz if state.vxyz is not None else state.vel.tolist()
        (r0, r1, r2), (v0, v1, v2), d = state.rot[:, 2].tolist(), vel, self.cfg.drag
        f = [r0 * thrust - d * v0, r1 * thrust - d * v1, r2 * thrust - d * v2]
        t = state.rot @ np.asarray(torque_body, float)
        if ext_force is not None:
            f = [a + b for a, b in zip(f, ext_force)]
        if ext_torque is not None:
            t = t + ext_torque
        self._force = f
        self._torque = t.tolist()
        self._at = state.xyz if state.xyz is not None else state.pos.tolist()

    def apply(self) -> None:
        """Apply the held command to the next ``stepSimulation`` (pybullet clears external
        forces after each call; with ``numSubSteps`` the force acts on every substep). The
        force acts at the centre of mass of the state it was computed from: call this before
        anything moves the body, as the simulator does."""
        p.applyExternalForce(self.body, -1, self._force, self._at, p.WORLD_FRAME, physicsClientId=self.client)
        p.applyExternalTorque(self.body, -1, self._torque, p.WORLD_FRAME, physicsClientId=self.client)
