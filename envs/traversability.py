"""Ground-truth traversability: the label GONet learns to predict from one image.

A view is traversable when the robot's footprint swept straight ahead is free: the rectangle from
the robot's centre to ``RADIUS + lookahead`` metres ahead and ``2 * (RADIUS + 0.02)`` m wide holds
no obstacle cell of robot height, no drop-off cell (occupancy grid at 5 cm, probed every 2.5 cm)
and no part of a person's disc (radius ``PERSON_RADIUS``). The default look-ahead, 0.6 m beyond
the front edge, is what four control periods at the top speed of 0.5 m/s cover (0.67 m).
"""

from __future__ import annotations

import numpy as np

from vunet_gym.envs.building import FREE, GRID_RES, BuildingPlan
from vunet_gym.envs.crowd import PERSON_RADIUS
from vunet_gym.envs.robot import RADIUS

LOOKAHEAD = 0.6
_MARGIN = 0.02


def is_traversable(plan: BuildingPlan, pose: np.ndarray, people: np.ndarray,
                   lookahead: float = LOOKAHEAD) -> bool:
    """True if the swept footprint ahead of ``pose`` (x m, y m, yaw rad) is free of obstacles,
    drop-offs and the people at ``people`` (n, 2) metres."""
    x, y, yaw = (float(v) for v in pose)
    length, half = RADIUS + lookahead, RADIUS + _MARGIN
    fx, fy = np.meshgrid(np.arange(0.0, length + 1e-9, GRID_RES / 2),
                         np.arange(-half, half + 1e-9, GRID_RES / 2))
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.stack([x + c * fx.ravel() - s * fy.ravel(), y + s * fx.ravel() + c * fy.ravel()],
                   axis=1)
    if np.any(plan.cell_values(pts) != FREE):
        return False
    rel = np.asarray(people, np.float64).reshape(-1, 2) - (x, y)
    local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
    nearest = np.stack([np.clip(local[:, 0], 0.0, length), np.clip(local[:, 1], -half, half)],
                       axis=1)
    return not bool(np.any(np.linalg.norm(local - nearest, axis=1) < PERSON_RADIUS))
