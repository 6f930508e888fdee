"""The default physics: a kinematic diff-drive base with swept-disc contacts (numpy, no pybullet).

The robot is a disc of radius ``ROBOT_RADIUS`` driven as a unicycle by its two wheels. Each
wheel's rim speed moves towards the commanded one (:func:`rim_speeds`) at no more than
``WHEEL_ACCEL`` m/s^2, so the twist ramps up and down as the 240 Hz dynamic robot's does
(``physics="dynamic"``, :class:`vunet_gym.envs.robot.Turtlebot`: torque- and friction-limited
wheels on a 5 kg base). A control period is integrated on the physics clock (``n`` samples of
1 / ``PHYSICS_HZ`` s), and the disc is tested at every sample against the floor footprints of the
boxes that reach into the body's height band (``BODY_BOTTOM`` .. ``BODY_TOP``: walls, furniture
legs and bodies; not table tops or chair seats above the body). The first sample whose disc
overlaps a footprint is a collision, as the dynamic robot's first physics contact is; the robot
stops at the sample before it, wheels at rest.

Why it is the default: the robot's contacts need only geometry, not 80 rigid-body solver steps
a period, and the two agree on recorded command sequences (``vunet-gym bench physics`` and
``tests/test_kinematics.py`` measure the agreement against the dynamic reference).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vunet_gym.envs.building import Box
from vunet_gym.envs.constants import (
    BODY_BOTTOM,
    BODY_TOP,
    CAMERA_HEIGHT,
    ROBOT_RADIUS,
    WHEEL_SEPARATION,
)

__all__ = ["WHEEL_ACCEL", "BoxContacts", "KinematicTurtlebot", "rim_speeds"]

WHEEL_ACCEL = 3.5
"""Largest change of a wheel's rim speed, m/s^2: the value whose one-period poses come closest to
the dynamic robot's on recorded command sequences (its wheels gain 3.5-4.3 m/s^2 from rest)."""


def rim_speeds(v: float, omega: float) -> tuple[float, float]:
    """(left, right) wheel rim speeds in m/s for a twist (v m/s, omega rad/s)."""
    half = omega * WHEEL_SEPARATION / 2
    return v - half, v + half


class BoxContacts:
    """The floor footprints of the boxes a robot body can touch, as arrays for a disc test.

    Args:
        boxes: the building's boxes; those entirely above ``BODY_TOP`` or below ``BODY_BOTTOM``
            are left out.
    """

    def __init__(self, boxes: Sequence[Box]) -> None:
        band = [b for b in boxes
                if b.center[2] - b.half[2] < BODY_TOP and b.center[2] + b.half[2] > BODY_BOTTOM]
        self.centers = np.array([b.center[:2] for b in band], np.float64).reshape(-1, 2)
        self.halves = np.array([b.half[:2] for b in band], np.float64).reshape(-1, 2)
        yaw = np.array([b.yaw for b in band], np.float64)
        self._cos, self._sin = np.cos(yaw), np.sin(yaw)
        self._reach = np.hypot(self.halves[:, 0], self.halves[:, 1])  # centre to a corner

    def gaps(self, xy: np.ndarray, radius: float, keep: np.ndarray | None = None) -> np.ndarray:
        """(K, M) gap in metres between a disc of ``radius`` at each point xy (K, 2) and each of
        the M footprints (those where the bool mask ``keep`` is set); <= 0 means they touch."""
        sel = slice(None) if keep is None else keep
        c, s, half = self._cos[sel], self._sin[sel], self.halves[sel]
        d = np.asarray(xy, np.float64).reshape(-1, 2)[:, None, :] - self.centers[sel][None]
        ox = np.abs(c * d[..., 0] + s * d[..., 1]) - half[:, 0]
        oy = np.abs(-s * d[..., 0] + c * d[..., 1]) - half[:, 1]
        outside = np.hypot(np.maximum(ox, 0.0), np.maximum(oy, 0.0))
        return outside + np.minimum(np.maximum(ox, oy), 0.0) - radius

    def first_contact(self, xy: np.ndarray, radius: float) -> int:
        """Index of the first point of the path xy (K, 2) where the disc touches a footprint,
        or -1 when it touches none."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        if not len(self.centers) or not len(xy):
            return -1
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        pad = (self._reach + radius)[:, None]
        near = np.all((self.centers + pad >= lo) & (self.centers - pad <= hi), axis=1)
        if not near.any():
            return -1
        touch = (self.gaps(xy, radius, near) <= 0.0).any(axis=1)
        return int(np.argmax(touch)) if touch.any() else -1


class KinematicTurtlebot:
    """The robot as a kinematic disc: the same interface as the dynamic ``Turtlebot``.

    Args:
        contacts: the building's footprints (:class:`BoxContacts`).
        period: seconds per control period, :meth:`advance`'s step.
        substeps: samples per control period (the physics clock's steps).
        x, y, yaw: start pose (metres, rad).
    """

    def __init__(self, contacts: BoxContacts, period: float, substeps: int, x: float = 0.0,
                 y: float = 0.0, yaw: float = 0.0) -> None:
        self.contacts = contacts
        self.period, self.substeps = float(period), int(substeps)
        self._pose = np.array([x, y, yaw], np.float64)
        self._wheels = np.zeros(2)  # (left, right) rim speeds, m/s
        self._target = np.zeros(2)

    def reset_pose(self, x: float, y: float, yaw: float) -> None:
        """Teleport the robot to (x, y, yaw) at rest."""
        self._pose = np.array([x, y, yaw], np.float64)
        self._wheels = np.zeros(2)
        self._target = np.zeros(2)

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pose (3,), wheel rim speeds (2,), commanded rim speeds (2,)): copies."""
        return self._pose.copy(), self._wheels.copy(), self._target.copy()

    def set_state(self, state: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Set the state from :meth:`state` (of this robot or a twin of it)."""
        self._pose, self._wheels, self._target = (np.array(a, np.float64) for a in state)

    def set_twist(self, v: float, omega: float) -> None:
        """Command the twist (v m/s forward, omega rad/s counter-clockwise) until changed."""
        self._target = np.array(rim_speeds(v, omega))

    def pose(self) -> np.ndarray:
        """(3,) [x m, y m, yaw rad], yaw wrapped to (-pi, pi]."""
        out = self._pose.copy()
        out[2] = math.atan2(math.sin(out[2]), math.cos(out[2]))
        return out

    def camera_pose(self) -> tuple[tuple[float, float, float], float]:
        """Camera position (x, y, z) in metres and heading yaw in rad."""
        x, y, yaw = self.pose()
        return (float(x), float(y), CAMERA_HEIGHT), float(yaw)

    def advance(self) -> bool:
        """Drive one control period under the commanded twist; True on a collision (the robot
        then rests at its last pose before the contact)."""
        path, wheels = self.path()
        hit = self.contacts.first_contact(path[:, :2], ROBOT_RADIUS)
        if hit < 0:
            self._pose, self._wheels = path[-1], wheels[-1]
            return False
        if hit > 0:
            self._pose = path[hit - 1]
        self._wheels = np.zeros(2)
        return True

    def path(self) -> tuple[np.ndarray, np.ndarray]:
        """The poses (n, 3) and wheel rim speeds (n, 2) at the end of each of the n = ``substeps``
        samples of the next control period, from the current state (which is not changed)."""
        n = self.substeps
        h = self.period / n
        reach = WHEEL_ACCEL * h * np.arange(1, n + 1)[:, None]  # (n, 1) largest change so far
        wheels = self._wheels + np.clip(self._target - self._wheels, -reach, reach)
        prev = np.vstack([self._wheels, wheels[:-1]])
        mean = (prev + wheels) / 2  # (n, 2) mean rim speeds over each sample
        v = mean.sum(axis=1) / 2
        w = (mean[:, 1] - mean[:, 0]) / WHEEL_SEPARATION
        yaw = self._pose[2] + h * np.cumsum(w)
        mid = yaw - h * w / 2
        x = self._pose[0] + h * np.cumsum(v * np.cos(mid))
        y = self._pose[1] + h * np.cumsum(v * np.sin(mid))
        return np.stack([x, y, yaw], axis=1), wheels
