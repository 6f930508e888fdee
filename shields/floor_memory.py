"""``FloorMemory``: what the floor maps of the last few periods said about the floor near the
robot, moved into the current view by odometry.

A one-frame floor map is blind where an obstacle fills the bottom of the lens: 0.1-0.4 m in
front of the robot a low box's face is a large uniform patch with no floor around it, and the
net reads it as floor, although it read the same box as an obstacle a period or two earlier,
from further away. The memory keeps the last ``steps`` "now" maps (k = 0) with the odometry
pose each was seen from; :meth:`FloorMemory.recall` reprojects each into the current view
through the floor plane (as :func:`vunet_gym.models.footprint.warp_floor_map` does, for the
near pixels only: a static, flat world) and keeps the lowest probability of each pixel, only
where the pixel's floor point lies within ``reach`` metres of the robot's centre (the near
field, where a miss becomes a contact within a period or two); elsewhere, and where no
remembered view saw the floor, it is 1 (no evidence). A person who walked on leaves a trace of
at most ``steps`` periods there.

A remembered map's evidence may fade with its age a (periods): it recalls
1 - (1 - p) ``fade`` ** a. Seen from further away a pixel covers more floor, so the soft band at
a wall's edge (p 0.5-0.9 there), moved into a nearer view, widens into floor the current view
sees free; fading lets it go sooner, while a box read at p 0.05-0.3 still counts.
"""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

from vunet_gym.envs.constants import CAMERA_HEIGHT, CONTROL_PERIOD
from vunet_gym.envs.lens import project_fisheye
from vunet_gym.models.footprint import floor_points, from_frame, pose_after, relative_pose

MEMORY_STEPS = 3  # periods a map is remembered (1 s)
MEMORY_REACH = 0.6  # metres from the robot's centre
MEMORY_FADE = 0.8  # a remembered map's evidence (1 - p) is scaled by this per period of age


class FloorMemory:
    """The last ``steps`` floor maps (S, S) of a view of side ``size`` px, with their poses."""

    def __init__(self, size: int, steps: int = MEMORY_STEPS, reach: float = MEMORY_REACH,
                 fade: float = MEMORY_FADE, dt: float = CONTROL_PERIOD) -> None:
        if steps < 1:
            raise ValueError(f"memory steps must be >= 1, got {steps}")
        if not reach > 0.0:
            raise ValueError(f"memory reach must be > 0 m, got {reach}")
        if not 0.0 < fade <= 1.0:
            raise ValueError(f"memory fade must be in (0, 1], got {fade}")
        self.size, self.steps, self.reach, self.fade, self.dt = size, steps, reach, fade, dt
        points, down = floor_points(size)
        self._near = down & (np.hypot(points[..., 0], points[..., 1]) <= reach)
        self._points = points[self._near]  # (M, 2) their floor points, robot frame, metres
        self.clear()

    def clear(self) -> None:
        """Forget every map (a new episode); the odometry restarts at the origin."""
        self._maps: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.steps)
        self._pose = np.zeros(3)

    def remember(self, floor: np.ndarray | None, twist: np.ndarray) -> None:
        """Keep ``floor`` (S, S), the map of the view the robot just left (None: no map of it),
        then move the pose on by ``twist`` (2,) [v m/s, omega rad/s], the odometry's twist over
        the period since. A map with a non-finite pixel is not kept (the shield stopped on it
        already)."""
        if floor is not None:
            floor = np.asarray(floor, np.float32)
            if floor.shape != (self.size, self.size):
                raise ValueError(f"floor map must be ({self.size}, {self.size}), "
                                 f"got {floor.shape}")
            if np.isfinite(floor).all():
                self._maps.append((floor, self._pose.copy()))
        dx, dy, dyaw = pose_after(np.asarray(twist, np.float64), 1, self.dt)
        c, s = np.cos(self._pose[2]), np.sin(self._pose[2])
        self._pose = self._pose + [c * dx - s * dy, s * dx + c * dy, dyaw]

    def recall(self) -> np.ndarray:
        """(S, S) float32: the lowest faded remembered floor probability of each pixel of the
        current view within ``reach``, 1 elsewhere (module docstring)."""
        near = np.ones(len(self._points), np.float32)
        centre = (self.size - 1) / 2.0
        for age, (floor, pose) in enumerate(reversed(self._maps), start=1):
            here = relative_pose(pose, self._pose)  # the current pose, in that view's frame
            px, py = from_frame(self._points, here)  # the near floor, in that view's frame
            uv = project_fisheye(np.stack([px, py, np.full_like(px, -CAMERA_HEIGHT)], axis=-1),
                                 self.size).astype(np.float32)
            seen = cv2.remap(floor, uv[None, :, 0], uv[None, :, 1], cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)[0]
            inside = np.hypot(uv[:, 0] - centre, uv[:, 1] - centre) <= self.size / 2.0 - 0.5
            np.minimum(near, 1.0 - (1.0 - np.where(inside, seen, 1.0)) * self.fade**age,
                       out=near)
        out = np.ones((self.size, self.size), np.float32)
        out[self._near] = near
        return out

    def __len__(self) -> int:
        return len(self._maps)
