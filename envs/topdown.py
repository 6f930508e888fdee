"""Top-down map of a building with the robot, people, goal and trajectory (uint8 RGB)."""

from __future__ import annotations

import cv2
import numpy as np

from vunet_gym.envs.building import DROP, OBSTACLE, BuildingPlan

_COLOURS = {"free": (236, 236, 230), "obstacle": (60, 60, 70), "drop": (190, 60, 50)}


def base_map(plan: BuildingPlan, height: int) -> tuple[np.ndarray, float]:
    """(map (height, W, 3) uint8, pixels per metre) with +y up and +x to the right."""
    img = np.empty(plan.grid.shape + (3,), np.uint8)
    img[:] = _COLOURS["free"]
    img[plan.grid == OBSTACLE] = _COLOURS["obstacle"]
    img[plan.grid == DROP] = _COLOURS["drop"]
    scale = height / plan.depth
    width = int(round(plan.width * scale))
    return cv2.resize(img[::-1], (width, height), interpolation=cv2.INTER_AREA), scale


def draw_state(base: np.ndarray, scale: float, depth: float, pose: np.ndarray,
               robot_radius: float, people: np.ndarray, person_radius: float,
               goal: np.ndarray, trail: np.ndarray, traversable: bool) -> np.ndarray:
    """Draw the dynamic state on a copy of ``base``; positions in world metres."""
    img = base.copy()

    def px(xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        return np.stack([xy[:, 0] * scale, (depth - xy[:, 1]) * scale], axis=1)

    def r(m: float) -> int:
        return max(2, int(round(m * scale)))

    if len(trail) > 1:
        cv2.polylines(img, [np.round(px(trail)).astype(np.int32)], False, (90, 140, 230), 1,
                      cv2.LINE_AA)
    g = np.round(px(goal)[0]).astype(int)
    cv2.drawMarker(img, tuple(int(v) for v in g), (30, 160, 60), cv2.MARKER_STAR, r(0.6), 2)
    for person in people:
        c = tuple(int(v) for v in np.round(px(person)[0]))
        cv2.circle(img, c, r(person_radius), (240, 150, 30), -1, cv2.LINE_AA)
    x, y, yaw = pose
    c = np.round(px((x, y))[0]).astype(int)
    tip = np.round(px((x + 2 * robot_radius * np.cos(yaw), y + 2 * robot_radius * np.sin(yaw)))[0])
    colour = (40, 90, 220) if traversable else (220, 30, 30)
    cv2.circle(img, tuple(int(v) for v in c), r(robot_radius), colour, -1, cv2.LINE_AA)
    cv2.line(img, tuple(int(v) for v in c), tuple(int(v) for v in tip.astype(int)), (0, 0, 0), 2,
             cv2.LINE_AA)
    return img

