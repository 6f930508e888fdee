"""A Turtlebot2 / Kobuki-like differential-drive robot built from primitives.

The body is a cylinder (radius 0.176 m) up to the camera mast, two driven wheels (radius 0.035 m,
separation 0.230 m) on revolute joints under velocity control, and two frictionless casters. It
is invisible (pybullet gives collision shapes default visuals; they are set fully transparent,
which TinyRenderer skips), so the robot never occludes its own camera; the top-down map draws it.
Base frame: origin at the wheel axle centre, x forward, y left, z up.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable

import numpy as np
import pybullet as p

from vunet_gym.envs.constants import (
    BODY_BOTTOM,
    BODY_TOP,
    CAMERA_HEIGHT,
    V_MAX,
    W_MAX,
    WHEEL_RADIUS,
    WHEEL_SEPARATION,
)
from vunet_gym.envs.constants import ROBOT_RADIUS as RADIUS
from vunet_gym.envs.kinematics import rim_speeds

__all__ = ["CAMERA_HEIGHT", "RADIUS", "V_MAX", "W_MAX", "WHEEL_RADIUS", "WHEEL_SEPARATION",
           "Turtlebot", "wheel_speeds"]
_CASTER_R = 0.012
_WHEEL_TORQUE = 2.0  # N m per wheel


def wheel_speeds(v: float, omega: float) -> tuple[float, float]:
    """(left, right) wheel angular velocities in rad/s for a twist (m/s, rad/s)."""
    left, right = rim_speeds(v, omega)
    return left / WHEEL_RADIUS, right / WHEEL_RADIUS


class Turtlebot:
    """The robot in one pybullet client, dynamic at the client's time step; ``pose()`` is
    (x, y, yaw) on the floor plane.

    Args:
        client: the pybullet client (its time step is the physics step).
        x, y, yaw: start pose (metres, rad).
        obstacles: body ids whose contact is a collision (the building's solids).
        substeps: physics steps per control period, :meth:`advance`'s step.
    """

    def __init__(self, client: int, x: float, y: float, yaw: float,
                 obstacles: Iterable[int] = (), substeps: int = 80) -> None:
        self.client = client
        self.obstacles, self.substeps = frozenset(obstacles), int(substeps)
        height = BODY_TOP - BODY_BOTTOM
        body_z = (BODY_BOTTOM + BODY_TOP) / 2 - WHEEL_RADIUS
        caster_z = _CASTER_R - WHEEL_RADIUS
        base = p.createCollisionShapeArray(
            [p.GEOM_CYLINDER, p.GEOM_SPHERE, p.GEOM_SPHERE],
            radii=[RADIUS, _CASTER_R, _CASTER_R],
            lengths=[height, 0.0, 0.0],
            collisionFramePositions=[[0, 0, body_z], [0.13, 0, caster_z], [-0.13, 0, caster_z]],
            physicsClientId=client,
        )
        wheel = p.createCollisionShape(p.GEOM_CYLINDER, radius=WHEEL_RADIUS, height=0.02,
                                       physicsClientId=client)
        axle = p.getQuaternionFromEuler((np.pi / 2, 0.0, 0.0))
        self.body = p.createMultiBody(
            baseMass=5.0, baseCollisionShapeIndex=base, baseVisualShapeIndex=-1,
            basePosition=(x, y, WHEEL_RADIUS),
            baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
            linkMasses=[0.2, 0.2], linkCollisionShapeIndices=[wheel, wheel],
            linkVisualShapeIndices=[-1, -1],
            linkPositions=[[0, WHEEL_SEPARATION / 2, 0], [0, -WHEEL_SEPARATION / 2, 0]],
            linkOrientations=[axle, axle], linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2, linkParentIndices=[0, 0],
            linkJointTypes=[p.JOINT_REVOLUTE] * 2, linkJointAxis=[[0, 0, 1]] * 2,
            physicsClientId=client,
        )
        p.changeDynamics(self.body, -1, lateralFriction=0.0, spinningFriction=0.0,
                         rollingFriction=0.0, physicsClientId=client)
        for link in (0, 1):
            p.changeDynamics(self.body, link, lateralFriction=1.0, physicsClientId=client)
        for link in (-1, 0, 1):
            p.changeVisualShape(self.body, link, rgbaColor=[1, 1, 1, 0], physicsClientId=client)
        self.set_twist(0.0, 0.0)

    def reset_pose(self, x: float, y: float, yaw: float) -> None:
        """Teleport the robot to (x, y, yaw) at rest."""
        orn = p.getQuaternionFromEuler((0.0, 0.0, yaw))
        self.set_state(((x, y, WHEEL_RADIUS), orn, (0, 0, 0), (0, 0, 0), ((0.0, 0.0),) * 2))
        self.set_twist(0.0, 0.0)

    def state(self) -> tuple:
        """The full dynamic state: base position, orientation, linear and angular velocity,
        and each wheel's (angle, speed); :meth:`set_state` puts it on a robot in another client."""
        c = self.client
        return (*p.getBasePositionAndOrientation(self.body, physicsClientId=c),
                *p.getBaseVelocity(self.body, physicsClientId=c),
                tuple(p.getJointState(self.body, j, physicsClientId=c)[:2] for j in (0, 1)))

    def set_state(self, state: tuple) -> None:
        """Set the state from :meth:`state` (of this robot or a twin of it)."""
        pos, orn, lin, ang, wheels = state
        c = self.client
        p.resetBasePositionAndOrientation(self.body, pos, orn, physicsClientId=c)
        p.resetBaseVelocity(self.body, lin, ang, physicsClientId=c)
        for j, (angle, speed) in enumerate(wheels):
            p.resetJointState(self.body, j, angle, speed, physicsClientId=c)

    def set_twist(self, v: float, omega: float) -> None:
        """Command wheel velocities for the twist (v m/s forward, omega rad/s counter-clockwise).

        The wheel joints spin about their local z, which the axle rotation maps to world -y for
        the left wheel's frame, hence the sign flip.
        """
        left, right = wheel_speeds(v, omega)
        p.setJointMotorControlArray(self.body, [0, 1], p.VELOCITY_CONTROL,
                                    targetVelocities=[-left, -right],
                                    forces=[_WHEEL_TORQUE] * 2, physicsClientId=self.client)

    def pose(self) -> np.ndarray:
        """(3,) [x m, y m, yaw rad] of the base on the floor plane."""
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        yaw = p.getEulerFromQuaternion(orn)[2]
        return np.array([pos[0], pos[1], yaw])

    def rim_speeds(self) -> np.ndarray:
        """(2,) measured (left, right) wheel rim speeds, m/s (forward positive)."""
        joints = p.getJointStates(self.body, [0, 1], physicsClientId=self.client)
        return -np.array([j[1] for j in joints]) * WHEEL_RADIUS

    def camera_pose(self) -> tuple[tuple[float, float, float], float]:
        """Camera position (x, y, z) in metres and heading yaw in rad."""
        x, y, yaw = self.pose()
        return (float(x), float(y), CAMERA_HEIGHT), float(yaw)

    def advance(self) -> bool:
        """Step the physics one control period under the commanded twist; True if the robot
        touched an obstacle after any physics step."""
        hit = False
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=self.client)
            hit = hit or self.touching(self.obstacles)
        return hit

    def touching(self, bodies: Collection[int]) -> bool:
        """True if the robot is in contact with any body in ``bodies``."""
        contacts = p.getContactPoints(bodyA=self.body, physicsClientId=self.client)
        return any(c[2] in bodies for c in contacts)
