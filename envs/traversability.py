"""Ground-truth traversability: the one-bit label GONet learns, the dense floor label, and the
free distance ahead.

A view is traversable when the robot's footprint swept straight ahead is free: the rectangle from
the robot's centre to ``RADIUS + lookahead`` metres ahead and ``2 * (RADIUS + 0.02)`` m wide holds
no obstacle cell of robot height, no drop-off cell (occupancy grid at 5 cm, probed every 2.5 cm)
and no part of a person's disc (radius ``PERSON_RADIUS``). The default look-ahead, 0.6 m beyond
the front edge, is what four control periods at the top speed of 0.5 m/s cover (0.67 m).

Dense label (:func:`floor_label`): a front-lens pixel is drivable floor when its ray points
down, reaches the floor plane (z = 0) unoccluded (the first surface along it is no nearer than
the floor, within ``FLOOR_TOLERANCE`` + ``FLOOR_REL_TOLERANCE`` x the distance, which absorbs
the z-buffer's nearest sampling at grazing angles: not a wall, furniture or a person), and meets
it at a point the robot's footprint could occupy (a FREE cell of the building plan, so not a
drop-off, outside every person's disc). Free distance
(:func:`free_distance`): how far the robot's centre can drive straight ahead before its disc
touches an obstacle, a drop-off or a person.
"""

from __future__ import annotations

import numpy as np

from vunet_gym.envs.building import FREE, GRID_RES, BuildingPlan
from vunet_gym.envs.crowd import PERSON_RADIUS
from vunet_gym.envs.robot import RADIUS

LOOKAHEAD = 0.6
_MARGIN = 0.02
FLOOR_TOLERANCE = 0.03  # metres
FLOOR_REL_TOLERANCE = 0.06  # of the distance to the floor along the ray
FREE_RANGE = 5.0  # metres: free distances are capped here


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


def floor_label(plan: BuildingPlan, position: np.ndarray, yaw: float, dirs: np.ndarray,
                ray_range: np.ndarray, people: np.ndarray) -> np.ndarray:
    """(S, S) bool drivable-floor label of a front-lens view (module docstring).

    Args:
        plan: the building.
        position: (3,) camera position, metres; yaw: its heading, rad.
        dirs: (S, S, 3) unit ray directions in the camera frame (x forward, y left, z up).
        ray_range: (S, S) distance along each ray to the first surface, metres (0 = no ray,
            e.g. outside the lens circle): the camera's ``fisheye_range`` view.
        people: (n, 2) people positions, metres.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    world = np.stack([c * dirs[..., 0] - s * dirs[..., 1], s * dirs[..., 0] + c * dirs[..., 1],
                      dirs[..., 2]], axis=-1)
    height = float(position[2])
    down = (ray_range > 0) & (world[..., 2] < -1e-6)
    to_floor = np.where(down, height / np.maximum(-world[..., 2], 1e-6), 0.0)
    floor = down & (ray_range >= (1 - FLOOR_REL_TOLERANCE) * to_floor - FLOOR_TOLERANCE)
    points = (np.asarray(position, np.float64)[:2] + world[..., :2] * to_floor[..., None])[floor]
    free = plan.cell_values(points) == FREE
    person = np.asarray(people, np.float64).reshape(-1, 2)
    if len(person):
        free &= np.linalg.norm(points[:, None] - person[None], axis=-1).min(axis=1) \
            >= PERSON_RADIUS
    label = np.zeros(ray_range.shape, bool)
    label[floor] = free
    return label


def free_distance(plan: BuildingPlan, pose: np.ndarray, people: np.ndarray,
                  max_range: float = FREE_RANGE) -> float:
    """Metres the robot's centre can drive straight ahead from ``pose`` (x m, y m, yaw rad)
    before its disc (radius ``RADIUS``) touches an obstacle or drop-off cell or a person's disc,
    probed every 2.5 cm; ``max_range`` if nothing is met."""
    x, y, yaw = (float(v) for v in pose)
    r = np.arange(0.0, max_range + 1e-9, GRID_RES / 2)
    pts = np.stack([x + np.cos(yaw) * r, y + np.sin(yaw) * r], axis=1)
    blocked = plan.free_clearance(pts) < RADIUS
    person = np.asarray(people, np.float64).reshape(-1, 2)
    if len(person):
        blocked |= np.linalg.norm(pts[:, None] - person[None], axis=-1).min(axis=1) \
            < RADIUS + PERSON_RADIUS
    return float(r[np.argmax(blocked)]) if blocked.any() else float(max_range)

