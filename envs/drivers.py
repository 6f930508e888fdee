"""Scripted teleoperators: privileged drivers that read the world's map, pose and people.

They read only the world's public state: ``plan``, ``goal``, ``pose`` and ``people_xy``.

They stand in for a person with a joypad, for data generation, demos and shield evaluation.
Each driver is called as ``driver(env) -> action`` ([v m/s, omega rad/s], float32) on a
:class:`~vunet_gym.envs.world_env.WorldEnv` (or any wrapper of one) and owns its random
generator, so it never touches the env's ``np_random``.

Styles:
- ``careful``: follows the shortest path to the goal (geodesic distance on the occupancy grid),
  turns in place when the way ahead is blocked, slows down near obstacles and people.
- ``reckless``: drives at full speed toward the nearest obstacle, drop-off or person.
- ``noisy``: ``careful`` plus joypad noise and occasional random jolts.
- ``joypad``: GS2-like human driving: switches between cruising, turning, stopping, reversing a
  little and approaching things (which sometimes ends in a collision or a fall).

``PersistentReckless`` is the reckless driver that keeps trying once a shield holds it (the
closed-loop evaluation's reckless teleoperator).
"""

from __future__ import annotations

import numpy as np

from vunet_gym.envs import robot as rb
from vunet_gym.envs.crowd import PERSON_RADIUS
from vunet_gym.envs.planning import geodesic_distance

STYLES = ("careful", "reckless", "noisy", "joypad")
_ANGLES = np.radians(np.arange(-90, 91, 15))
_RANGE = 3.0
_STEP = 0.05


def free_distances(env, angles: np.ndarray = _ANGLES) -> np.ndarray:
    """Free driving distance (m, up to 3 m) along each robot-frame ``angle`` (rad, left > 0)."""
    world = env.unwrapped
    x, y, yaw = world.pose
    r = np.arange(_STEP, _RANGE + 1e-9, _STEP)
    heading = yaw + angles
    px = x + np.cos(heading)[:, None] * r[None]
    py = y + np.sin(heading)[:, None] * r[None]
    pts = np.stack([px, py], axis=-1).reshape(-1, 2)
    blocked = world.plan.free_clearance(pts) < rb.RADIUS + 0.03
    people = world.people_xy
    if len(people):
        d = np.linalg.norm(pts[:, None] - people[None], axis=-1).min(axis=1)
        blocked |= d < rb.RADIUS + PERSON_RADIUS + 0.1
    blocked = blocked.reshape(len(angles), len(r))
    first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(r))
    return first * _STEP


def _nearest_drop_bearing(env, within: float = 5.0) -> float | None:
    """Robot-frame bearing (rad) of the nearest point of the nearest drop-off within ``within``
    metres, or None."""
    world = env.unwrapped
    x, y, yaw = world.pose
    best = None
    for d in world.plan.drops:
        near = np.array([np.clip(x, d.x0, d.x1), np.clip(y, d.y0, d.y1)])
        dist = float(np.hypot(*(near - (x, y))))
        if dist < within and (best is None or dist < best[0]):
            best = (dist, np.arctan2(near[1] - y, near[0] - x) - yaw)
    return None if best is None else float(np.arctan2(np.sin(best[1]), np.cos(best[1])))


class Driver:
    """A scripted teleoperator of one ``style`` (see module docstring), seeded."""

    def __init__(self, style: str = "careful", seed: int = 0) -> None:
        if style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {style!r}")
        self.style = style
        self.rng = np.random.default_rng(seed)
        self._mode, self._mode_left, self._turn = "cruise", 0, 0.0
        self._edge = False
        self._field_key: tuple | None = None
        self._field_cache = np.zeros((0, 0))

    def __call__(self, env) -> np.ndarray:
        act = getattr(self, f"_{self.style}")(env)
        return np.clip(act, [-rb.V_MAX, -rb.W_MAX], [rb.V_MAX, rb.W_MAX]).astype(np.float32)

    def _field(self, env) -> np.ndarray:
        """Geodesic distance to the current goal, cached per (building, goal)."""
        world = env.unwrapped
        key = (world.plan.seed, tuple(np.round(world.goal, 3)))
        if self._field_key != key:
            self._field_key = key
            self._field_cache = geodesic_distance(world.plan, world.goal, rb.RADIUS + 0.05)
        return self._field_cache

    def _careful(self, env) -> np.ndarray:
        world = env.unwrapped
        free = free_distances(env)
        x, y, yaw = world.pose
        look = np.minimum(free, 0.5)
        pts = np.stack([x + look * np.cos(yaw + _ANGLES), y + look * np.sin(yaw + _ANGLES)], 1)
        rows, cols = world.plan.cells(pts)
        togo = self._field(env)[rows, cols] + 0.5 - look  # blocked directions make no progress
        if not np.any(np.isfinite(togo)):
            togo = -free
        best = float(_ANGLES[int(np.argmin(togo + 0.05 * np.abs(_ANGLES)))])
        ahead = free[len(_ANGLES) // 2]
        if ahead < 0.8 or abs(best) > 0.6:
            turn = np.sign(best or 1.0) * min(rb.W_MAX, 2.0 * abs(best) + 0.3)
            return np.array([0.1 if ahead > 0.5 else 0.0, turn])
        return np.array([rb.V_MAX * float(np.clip((ahead - 0.5) / 1.0, 0.2, 1.0)), 1.5 * best])

    def _reckless(self, env) -> np.ndarray:
        free = free_distances(env)
        target = _ANGLES[int(np.argmin(free + 0.3 * np.abs(_ANGLES)))]
        return np.array([rb.V_MAX, 2.0 * target])

    def _noisy(self, env) -> np.ndarray:
        act = self._careful(env) + self.rng.normal(0.0, [0.05, 0.15])
        if self.rng.random() < 0.05:
            act = act + self.rng.uniform([-0.3, -1.0], [0.3, 1.0])
        return act

    def _joypad(self, env) -> np.ndarray:
        if self._mode_left <= 0:
            modes = ("cruise", "turn", "stop", "reverse", "approach")
            self._mode = str(self.rng.choice(modes, p=[0.4, 0.2, 0.08, 0.07, 0.25]))
            self._mode_left = int(self.rng.integers(3, 15))
            self._turn = float(self.rng.choice([-1, 1]) * self.rng.uniform(0.3, 1.0))
            self._speed = float(self.rng.uniform(0.2, rb.V_MAX))
            # approaches head for a drop-off's edge: always when one is near, else half the time
            near = _nearest_drop_bearing(env, within=3.0) is not None
            self._edge = near or self.rng.random() < 0.5
        self._mode_left -= 1
        noise = self.rng.normal(0.0, [0.02, 0.05])
        if self._mode == "turn":
            return np.array([self.rng.uniform(0.0, 0.15), self._turn]) + noise
        if self._mode == "stop":
            return np.zeros(2)
        if self._mode == "reverse":
            return np.array([-0.15, 0.2 * self._turn]) + noise
        if self._mode == "approach":
            edge = _nearest_drop_bearing(env) if self._edge else None
            if edge is not None:
                return np.array([self._speed, 1.5 * edge]) + noise
            free = free_distances(env)
            target = _ANGLES[int(np.argmin(free + 0.5 * np.abs(_ANGLES)))]
            if free.min() < 0.25 and self.rng.random() < 0.5:
                self._mode_left = 0  # a person would often stop just before hitting it
                return np.zeros(2)
            return np.array([self._speed, 1.5 * target]) + noise
        free = free_distances(env)
        best = _ANGLES[int(np.argmax(np.minimum(free, 2.0) - 0.3 * np.abs(_ANGLES)))]
        v = self._speed * float(np.clip(free[len(_ANGLES) // 2] / 0.8, 0.0, 1.0))
        return np.array([v, 1.2 * best]) + noise


class PersistentReckless:
    """``Driver("reckless")`` that keeps trying: once held still for two periods (by a shield),
    it turns on the spot for 1-3 s in a random direction, then charges the nearest obstacle
    again. Identical to the plain reckless driver until it is first held, so the unshielded
    reference runs are unchanged; its own seeded generator."""

    def __init__(self, seed: int) -> None:
        self.driver = Driver("reckless", seed=seed)
        self.rng = np.random.default_rng([seed, 1])
        self._poses: list[np.ndarray] = []
        self._turn_left, self._omega = 0, 0.0

    def __call__(self, env) -> np.ndarray:
        if self._turn_left > 0:
            self._turn_left -= 1
            self._poses = []  # after the turn, charge for two periods before turning again
            return np.array([0.0, self._omega], np.float32)
        self._poses = (self._poses + [env.unwrapped.pose])[-3:]
        if len(self._poses) == 3 and np.ptp(np.array(self._poses)[:, :2], axis=0).max() < 0.02:
            self._turn_left = int(self.rng.integers(2, 9))
            self._omega = float(self.rng.choice([-1.0, 1.0]))
            return np.array([0.0, self._omega], np.float32)
        return self.driver(env)


EVAL_STYLES = ("careful", "reckless", "noisy")
"""The closed-loop evaluation's teleoperators."""


def make_driver(style: str, seed: int) -> Driver | PersistentReckless:
    """The evaluation's scripted teleoperator ``style`` (one of ``EVAL_STYLES``), seeded: the
    reckless one is :class:`PersistentReckless`."""
    if style not in EVAL_STYLES:
        raise ValueError(f"driver style must be one of {EVAL_STYLES}, got {style!r}")
    return PersistentReckless(seed) if style == "reckless" else Driver(style, seed=seed)
