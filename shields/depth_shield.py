"""``DepthShield``: the paper's Kinect baseline turned into a shield on the same interface.

The forward depth image (the env's ``depth`` observation, or rendered on demand) becomes points
on the floor plane, robot frame (x forward, y left, metres): obstacle points are those between
``OBSTACLE_BAND`` heights above the floor; points seen below the floor (through a drop-off) are
placed where their ray crosses the floor. A path scores p(t + k) = 1.0 if the robot's disc
(radius + ``MARGIN``) swept along it up to step k meets no point and no point lies in the
corridor ``threshold`` metres beyond its front edge at step k (robot width + 2 cm, straight
ahead: the ground-truth label's footprint), else 0.0. The paper's rule, "untraversable if an
obstacle is closer than a threshold", is the k = 0 case; ``fit_depth_threshold`` picks the
threshold with the highest accuracy on validation frames, as the paper does.

Kinect limits that the baseline inherits: 58 x 45 degree field of view (what a turning path
reaches outside it counts as free), nothing below 0.5 m range (a frame whose lower centre is
mostly blank counts as blocked), and no motion of people.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from vunet_gym.envs.robot import CAMERA_HEIGHT, RADIUS
from vunet_gym.envs.traversability import LOOKAHEAD
from vunet_gym.envs.world_env import WorldEnv
from vunet_gym.shields.base import Entry, Shield

OBSTACLE_BAND = (0.05, 0.45)  # metres above the floor that the robot's body can hit
DROP_BELOW = -0.05  # metres: a point this far below the floor is seen through a drop-off
MARGIN = 0.03  # metres added to the robot radius for the swept-disc test
HALF_WIDTH = RADIUS + 0.02  # half-width of the look-ahead corridor (as the ground-truth label)
SUBSTEPS = 4  # disc positions per control period for the swept test
BLIND_FRACTION = 0.5  # valid share of the lower-centre block below which a frame is "too close"
DEFAULT_THRESHOLD = LOOKAHEAD  # metres beyond the front edge (0.6, the ground truth's)


def depth_points(depth: np.ndarray, fov_deg: tuple[float, float]) -> tuple[np.ndarray, bool]:
    """Obstacle points (N, 2) [x, y] metres in the robot frame from a z-depth image (h, w)
    metres (0 = invalid) of a forward camera with (horizontal, vertical) field of view
    ``fov_deg``, and whether the frame is blind (lower centre mostly invalid: too close)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    s = ((u + 0.5) / w * 2.0 - 1.0) * math.tan(math.radians(fov_deg[0]) / 2.0)
    t = (1.0 - (v + 0.5) / h * 2.0) * math.tan(math.radians(fov_deg[1]) / 2.0)
    z = np.asarray(depth, np.float64)
    valid = np.isfinite(z) & (z > 0)
    height = CAMERA_HEIGHT + t * z
    x, y = z, -s * z
    obstacle = valid & (height >= OBSTACLE_BAND[0]) & (height <= OBSTACLE_BAND[1])
    drop = valid & (height < DROP_BELOW)
    to_floor = CAMERA_HEIGHT / np.maximum(CAMERA_HEIGHT - height, 1e-6)  # ray scale at z = 0
    pts = np.concatenate([np.stack([x[obstacle], y[obstacle]], 1),
                          np.stack([(x * to_floor)[drop], (y * to_floor)[drop]], 1)])
    lower_centre = valid[3 * h // 4:, w // 4: 3 * w // 4]
    return pts, bool(lower_centre.mean() < BLIND_FRACTION)


def path_poses(twists: np.ndarray, dt: float, substeps: int = SUBSTEPS) -> np.ndarray:
    """Robot-frame poses (rows, H * substeps + 1, 3) [x, y, yaw] holding each twist of
    ``twists`` (rows, H, 2) for ``dt`` seconds (exact unicycle arcs), starting at the origin."""
    rows, horizon = twists.shape[:2]
    per = np.repeat(twists, substeps, axis=1) * (dt / substeps)  # (rows, H*sub, 2) [ds, dyaw]
    poses = np.zeros((rows, horizon * substeps + 1, 3))
    for i in range(per.shape[1]):
        x, y, yaw = poses[:, i].T
        ds, dyaw = per[:, i].T
        mid = yaw + dyaw / 2
        chord = ds * np.sinc(dyaw / (2 * np.pi))  # 2 r sin(dyaw / 2): the arc's chord
        poses[:, i + 1] = np.stack([x + chord * np.cos(mid), y + chord * np.sin(mid),
                                    yaw + dyaw], 1)
    return poses


def corridor_clearance(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Free length (...,) metres beyond the front edge straight ahead of each pose (..., 3) in
    a corridor of half-width ``HALF_WIDTH``; inf if no point of ``points`` (N, 2) is in it."""
    if len(points) == 0:
        return np.full(poses.shape[:-1], np.inf)
    rel = points[None] - poses.reshape(-1, 1, 3)[..., :2]
    c, s = np.cos(poses.reshape(-1, 1, 3)[..., 2]), np.sin(poses.reshape(-1, 1, 3)[..., 2])
    ahead, side = c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]
    inside = (ahead >= 0) & (np.abs(side) <= HALF_WIDTH)
    free = np.where(inside, ahead - RADIUS, np.inf).min(axis=1)
    return np.maximum(free, 0.0).reshape(poses.shape[:-1])


def path_scores(points: np.ndarray, blind: bool, twists: np.ndarray, dt: float,
                threshold: float) -> np.ndarray:
    """Depth scores (rows, H + 1) of ``twists`` (rows, H, 2) (see module docstring)."""
    rows, horizon = twists.shape[:2]
    if blind:
        return np.zeros((rows, horizon + 1))
    poses = path_poses(twists, dt)
    if len(points):
        d = np.linalg.norm(poses[:, :, None, :2] - points[None, None], axis=-1).min(axis=2)
        hit = d < RADIUS + MARGIN
    else:
        hit = np.zeros(poses.shape[:2], bool)
    swept_clear = ~np.maximum.accumulate(hit, axis=1)[:, ::SUBSTEPS]  # (rows, H + 1)
    ahead_clear = corridor_clearance(points, poses[:, ::SUBSTEPS]) > threshold
    return (swept_clear & ahead_clear).astype(np.float64)


def fit_depth_threshold(depths: np.ndarray, traversable: np.ndarray,
                        fov_deg: tuple[float, float] = (58.0, 45.0),
                        candidates: np.ndarray | None = None) -> tuple[float, float]:
    """The corridor threshold (metres) with the highest accuracy of "free straight ahead beyond
    the threshold" against the ground truth, and that accuracy.

    Args:
        depths: (N, h, w) z-depth frames, metres (0 = invalid).
        traversable: (N,) ground-truth labels.
        fov_deg: the depth camera's (horizontal, vertical) field of view, degrees.
        candidates: thresholds to try (default 0.1 .. 1.5 m by 5 cm).
    """
    depths, labels = np.asarray(depths), np.asarray(traversable, bool)
    if depths.ndim != 3 or len(depths) != len(labels) or len(labels) == 0:
        raise ValueError(f"need depths (N, h, w) and traversable (N,), N > 0, got "
                         f"{depths.shape} and {labels.shape}")
    candidates = np.arange(0.1, 1.5001, 0.05) if candidates is None else np.asarray(candidates)
    free = np.empty(len(depths))
    for i, d in enumerate(depths):
        pts, blind = depth_points(d, fov_deg)
        free[i] = 0.0 if blind else corridor_clearance(pts, np.zeros(3))
    accuracy = ((free[None] > candidates[:, None]) == labels[None]).mean(axis=1)
    best = int(np.argmax(accuracy))
    return float(candidates[best]), float(accuracy[best])


class DepthShield(Shield):
    """The depth-threshold shield (see module docstring).

    Args:
        env, mode, and the keyword arguments of :class:`~vunet_gym.shields.base.Shield`.
        threshold: corridor length beyond the robot's front edge that must be free, metres
            (default 0.6 = the ground-truth label's; fit it with ``fit_depth_threshold``).

    Uses ``obs["depth"]`` (h, w) float metres when the observation space has it (the env made
    with ``depth=True``); otherwise it renders the depth view itself each step, with its own
    generator for the sensor noise. Either way ``env`` must wrap a vunet_gym world env (its depth
    camera's field of view and control period).
    """

    observation_hint = "Make the env with depth=True, or leave depth out of its observations."

    def __init__(self, env: gym.Env, mode: str = "multipath",
                 threshold: float = DEFAULT_THRESHOLD, **shield_kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, mode=mode, threshold=threshold,
                                                 **shield_kwargs)
        super().__init__(env, mode, **shield_kwargs)
        if not threshold >= 0.0:
            raise ValueError(f"threshold must be >= 0 metres, got {threshold}")
        if not isinstance(env.unwrapped, WorldEnv):
            raise ValueError(f"DepthShield needs a vunet_gym world env (e.g. "
                             f"gym.make('vunet_gym/Static-v0')) under its wrappers, got "
                             f"{type(env.unwrapped).__name__}")
        self.threshold = threshold
        space = env.observation_space
        self.renders_depth = not (isinstance(space, gym.spaces.Dict) and "depth" in space.spaces)
        self._check_observations(space)

    def observation_needs(self) -> dict[str, Entry]:
        """``depth`` (h, w) float metres, unless the shield renders it itself."""
        return {} if self.renders_depth else {"depth": Entry((None, None), np.floating)}

    def depth_image(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """(h, w) metres: the observation's, or one rendered with the shield's generator."""
        if not self.renders_depth:
            return obs["depth"]
        world = self.env.unwrapped
        camera, saved = world.camera, world.camera.rng
        camera.rng = self.rng
        try:
            return camera.render(*world.robot.camera_pose(), views=("depth",))["depth"]
        finally:
            camera.rng = saved

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        world = self.env.unwrapped
        points, blind = depth_points(self.depth_image(obs), world.camera.depth_fov_deg)
        return path_scores(points, blind, twists, world.dt, self.threshold)
