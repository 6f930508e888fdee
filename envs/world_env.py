"""Gymnasium environments: a Turtlebot with a fisheye camera in a procedural building.

Ids (registered on ``import vunet_gym``): ``vunet_gym/Static-v0`` (GS2-like: static building, no
people), ``vunet_gym/Pedestrians-v0`` (people walking around), ``vunet_gym/Crossing-v0`` (people
crossing the robot's path, like the paper's pedestrian data set).

## Action
``Box([-0.5, -1.0], [0.5, 1.0], float32)``: the twist command [v m/s, omega rad/s] held for one
control period (1/3 s by default). Finite out-of-range values are clipped (the executed twist is
``info["twist_cmd"]``); NaN or inf raises ``ValueError``.

## Observation
``Dict``: ``image`` (S, S, 3) uint8 camera view at this step (``config["image_view"]`` picks
fisheye / equirect / dual_fisheye; shapes differ accordingly), ``prev_image`` the view one
step earlier (both left out, and not rendered, with ``image_view=None``: for policies that see
only depth and the goal), ``twist`` (2,) float32 the measured (odometry) twist over the last
period, ``goal`` (2,) float32 [distance m, bearing rad] of the goal in the robot frame (bearing
> 0 = to the left). With ``config["depth"]`` also ``depth`` (h, w) float32 metres (0 = invalid).

## Rewards
``progress_weight * (previous goal distance - goal distance) - time_penalty``, minus
``collision_penalty`` on a collision or fall, plus ``goal_bonus`` on reaching the goal.

## Termination
On a collision (contact with a wall or furniture, or the robot disc overlapping a person's disc),
a fall (the robot's centre over a drop-off: a Kobuki tips over the edge there) or reaching the
goal (within ``goal_radius``). Truncation comes from the registered ``max_episode_steps`` (300).

## Info
``collision``, ``fall`` (bool), ``cost`` (1.0 on a safety violation, else 0.0: the
Safety-Gymnasium convention), ``traversable`` (bool, see :meth:`WorldEnv.traversable`),
``pose`` (3,) [x, y, yaw], ``twist_cmd`` (2,) executed command, ``odom_twist`` (2,) measured twist,
``building`` (the building seed), ``success`` (goal reached), ``people`` (n, 2) positions,
``free_distance`` (metres the robot can drive straight ahead, capped at 5 m), and with
``config["floor_labels"]`` ``floor`` (S, S) bool: the front lens's drivable-floor label
(:func:`vunet_gym.envs.traversability.floor_label`, from the same cube-face renders).

## Physics
``config["physics"]``: ``"kinematic"`` (default) drives the robot as a disc whose wheels ramp
to the commanded twist, with contacts from a swept-disc test against the building's boxes on
the physics clock (:mod:`vunet_gym.envs.kinematics`); ``"dynamic"`` steps pybullet's rigid-body
robot at ``physics_hz`` (240 Hz), the reference the kinematic one is checked against
(``vunet-gym bench physics``). People, falls and every picture are the same in both.

## Looks
``config["looks"]``: ``"default"``, the buildings every evaluation drives; ``"varied"``, the
same buildings (the same geometry, obstacles and labels) with every surface, rugs and the
lighting drawn anew (:data:`vunet_gym.envs.building.LOOKS`), for training data.

## Ground-truth traversability
``traversable``: the robot's footprint swept ``traversable_lookahead`` m straight ahead is free
of obstacles, drop-offs and people; defined in :mod:`vunet_gym.envs.traversability`.
"""

from __future__ import annotations

import copy
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium import spaces

from vunet_gym.envs import robot as rb
from vunet_gym.envs.building import DROP, LOOKS, BuildingPlan, generate_building
from vunet_gym.envs.camera import Camera, fisheye_directions
from vunet_gym.envs.constants import CONTROL_HZ, PHYSICS_HZ
from vunet_gym.envs.crowd import PERSON_RADIUS, Crowd
from vunet_gym.envs.humanoid import Humanoid, random_outfit
from vunet_gym.envs.kinematics import BoxContacts, KinematicTurtlebot
from vunet_gym.envs.scene import Scene, build_scene
from vunet_gym.envs.topdown import base_map, draw_state
from vunet_gym.envs.traversability import LOOKAHEAD, floor_label, free_distance, is_traversable

IMAGE_VIEWS = ("fisheye", "equirect", "dual_fisheye")
PHYSICS = ("kinematic", "dynamic")


def default_config() -> dict[str, Any]:
    """The configuration keys and their defaults (override any by keyword)."""
    return {
        "buildings": None,  # building seeds to draw from at reset; None = any seed
        "n_people": 0,
        "scenario": "wander",  # crowd scenario: wander | crossing | towards | away | mixed
        "image_view": "fisheye",  # what obs["image"] holds; None: no image (not rendered)
        "image_size": 128,  # fisheye lens size S in pixels (equirect height is S too)
        "depth": False,  # add obs["depth"], the Kinect-like forward depth image
        "floor_labels": False,  # add info["floor"], the front lens's drivable-floor label
        "physics": "kinematic",  # kinematic (swept-disc contacts) | dynamic (240 Hz rigid bodies)
        "looks": "default",  # the buildings' surfaces: default | varied (envs.building.LOOKS)
        "control_hz": CONTROL_HZ,
        "physics_hz": PHYSICS_HZ,  # the physics clock: dynamic steps / kinematic contact samples
        "goal_distance": (3.0, 8.0),  # metres, range the goal is drawn from
        "goal_radius": 0.3,
        "start_clearance": 0.45,  # metres from obstacles for the robot's start
        "traversable_lookahead": LOOKAHEAD,  # metres beyond the robot's front edge
        "progress_weight": 1.0,
        "time_penalty": 0.01,
        "collision_penalty": 10.0,
        "goal_bonus": 10.0,
        "map_height": 320,  # rgb_array render height in pixels
    }


def check_action(action, space: spaces.Box) -> np.ndarray:
    """(2,) float64 twist [v, omega] clipped to ``space``; ValueError on a wrong shape or a
    NaN / inf entry (Gymnasium's convention: finite out-of-range actions are clipped)."""
    a = np.asarray(action, np.float64)
    if a.shape != (2,):
        raise ValueError(f"action must have shape (2,) [v, omega], got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action contains NaN or inf: {a.tolist()}")
    return np.clip(a, space.low, space.high)


class WorldEnv(gym.Env):
    """A Turtlebot-like robot with a THETA-S-like camera in a procedural building.

    Configure with keyword overrides of :func:`default_config` (HighwayEnv style); unknown keys
    raise ``ValueError`` listing the valid ones. One pybullet client (DIRECT) per env; ``close()``
    disconnects it. Pickling an env pickles its configuration: the copy is a fresh env.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}
    _DEFAULTS: dict[str, Any] = {}

    def __init__(self, render_mode: str | None = None, **config: Any) -> None:
        self.config = self._make_config(config)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.config
        if cfg["physics_hz"] % cfg["control_hz"]:
            raise ValueError(f"physics_hz {cfg['physics_hz']} must be a multiple of control_hz "
                             f"{cfg['control_hz']}")
        if cfg["physics"] not in PHYSICS:
            raise ValueError(f"physics must be one of {PHYSICS}, got {cfg['physics']!r}")
        if cfg["looks"] not in LOOKS:
            raise ValueError(f"looks must be one of {LOOKS}, got {cfg['looks']!r}")
        if cfg["image_view"] not in (*IMAGE_VIEWS, None):
            raise ValueError(f"image_view must be one of {IMAGE_VIEWS} or None, got "
                             f"{cfg['image_view']!r}")
        self.dt = 1.0 / cfg["control_hz"]
        self._substeps = cfg["physics_hz"] // cfg["control_hz"]
        self.client = p.connect(p.DIRECT)
        self.camera = Camera(self.client, fisheye_size=cfg["image_size"],
                             equirect_height=cfg["image_size"])
        self._views = (((cfg["image_view"],) if cfg["image_view"] else ())
                       + (("depth",) if cfg["depth"] else ())
                       + (("fisheye_range",) if cfg["floor_labels"] else ()))
        self._lens_dirs = fisheye_directions(cfg["image_size"], self.camera.fov_deg)[0]
        self.action_space = spaces.Box(np.array([-rb.V_MAX, -rb.W_MAX], np.float32),
                                       np.array([rb.V_MAX, rb.W_MAX], np.float32))
        s = cfg["image_size"]
        shape = {"fisheye": (s, s, 3), "equirect": (s, 2 * s, 3), "dual_fisheye": (s, 2 * s, 3)}
        obs = {}
        if cfg["image_view"]:
            image = spaces.Box(0, 255, shape[cfg["image_view"]], np.uint8)
            obs = {"image": image, "prev_image": image}
        obs |= {
            "twist": spaces.Box(np.array([-2 * rb.V_MAX, -2 * rb.W_MAX], np.float32),
                                np.array([2 * rb.V_MAX, 2 * rb.W_MAX], np.float32)),
            "goal": spaces.Box(np.array([0.0, -np.pi], np.float32),
                               np.array([np.inf, np.pi], np.float32)),
        }
        if cfg["depth"]:
            h, w = self.camera.depth_size[1], self.camera.depth_size[0]
            obs["depth"] = spaces.Box(0.0, np.inf, (h, w), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.plan: BuildingPlan | None = None
        self.scene: Scene | None = None
        self.robot: rb.Turtlebot | KinematicTurtlebot | None = None
        self.people: list[Humanoid] = []
        self.crowd: Crowd | None = None
        self._twin: WorldEnv | None = None  # simulate()'s look-ahead world

    @classmethod
    def _make_config(cls, overrides: dict[str, Any]) -> dict[str, Any]:
        cfg = default_config() | cls._DEFAULTS
        unknown = sorted(set(overrides) - set(cfg))
        if unknown:
            raise ValueError(f"unknown config keys {unknown}; valid keys: {sorted(cfg)}")
        return cfg | overrides

    def __reduce__(self):
        return (_rebuild, (type(self), self.render_mode, self.config))

    # ----------------------------------------------------------------- world set-up
    def _load_building(self, seed: int) -> None:
        """(Re)build the pybullet world for building ``seed``; reuses it if unchanged."""
        if self.plan is not None and self.plan.seed == seed:
            return
        p.resetSimulation(physicsClientId=self.client)
        dynamic = self.config["physics"] == "dynamic"
        if dynamic:
            p.setGravity(0, 0, -9.81, physicsClientId=self.client)
            p.setTimeStep(1.0 / self.config["physics_hz"], physicsClientId=self.client)
        self.plan = generate_building(seed, self.config["looks"])
        self.scene = build_scene(self.plan, self.client, collisions=dynamic)
        light = self.plan.light
        self.camera.set_lighting(light.direction, light.ambient, light.diffuse)
        if dynamic:
            self.robot = rb.Turtlebot(self.client, 1.0, 1.0, 0.0, obstacles=self.scene.solids,
                                      substeps=self._substeps)
        else:
            self.robot = KinematicTurtlebot(BoxContacts(self.plan.boxes), self.dt,
                                            self._substeps, 1.0, 1.0, 0.0)
        looks = np.random.default_rng(seed)  # people's looks belong to the building
        self.people = [Humanoid(self.client, height=float(looks.uniform(1.55, 1.85)),
                                rgba=random_outfit(looks)) for _ in range(self.config["n_people"])]
        self._map, self._map_scale = base_map(self.plan, self.config["map_height"])

    def sample_goal(self, start: np.ndarray) -> np.ndarray:
        """A free goal (2,) [x m, y m] at a distance in ``config["goal_distance"]`` of ``start``
        (2,), if one is found in 100 draws from ``np_random``."""
        lo, hi = self.config["goal_distance"]
        goal = self.plan.sample_free(self.np_random, 0.4)
        for _ in range(100):
            if lo <= np.linalg.norm(goal - start) <= hi:
                break
            goal = self.plan.sample_free(self.np_random, 0.4)
        return goal

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options={"building": k}`` forces building seed ``k``."""
        super().reset(seed=seed)
        options = options or {}
        buildings = self.config["buildings"]
        if "building" in options:
            building = int(options["building"])
        elif buildings:
            building = int(buildings[int(self.np_random.integers(len(buildings)))])
        else:
            building = int(self.np_random.integers(0, 2**31 - 1))
        self._load_building(building)
        start = self.plan.sample_free(self.np_random, self.config["start_clearance"])
        yaw = float(self.np_random.uniform(-np.pi, np.pi))
        self.robot.reset_pose(start[0], start[1], yaw)
        self.goal = self.sample_goal(start)
        self._pose = self.robot.pose()
        self.crowd = None
        if self.people:
            self.crowd = Crowd(self.plan.segments(), self.plan.sample_free, self.np_random,
                               n=len(self.people), scenario=self.config["scenario"],
                               robot_pose=tuple(self._pose), robot_radius=rb.RADIUS,
                               stride_length=[h.stride_length for h in self.people])
            self._pose_people()
        self.camera.rng = np.random.default_rng(int(self.np_random.integers(0, 2**31 - 1)))
        self._twist = np.zeros(2, np.float32)
        self._frame = self._render_views()
        self._prev_image = self._frame.get(self.config["image_view"])
        self._trail = [self._pose[:2].copy()]
        return self._observation(), self._info(np.zeros(2), False, False, False)

    def place_robot(self, x: float, y: float, yaw: float) -> tuple[dict[str, np.ndarray],
                                                                   dict[str, Any]]:
        """Teleport the robot to (x m, y m, yaw rad) at rest; returns (observation, info) as
        ``reset`` does. For tests and scripted set-ups; the previous image becomes the current
        one."""
        self.robot.reset_pose(x, y, yaw)
        self._pose = self.robot.pose()
        self._twist = np.zeros(2, np.float32)
        self._frame = self._render_views()
        self._prev_image = self._frame.get(self.config["image_view"])
        return self._observation(), self._info(np.zeros(2), False, False, False)

    # ----------------------------------------------------------------- public state
    @property
    def pose(self) -> np.ndarray:
        """(3,) [x m, y m, yaw rad] of the robot now (a copy)."""
        return self._pose.copy()

    @property
    def people_xy(self) -> np.ndarray:
        """(n, 2) positions of the people now, metres (a copy; (0, 2) without people)."""
        return self._people_xy().copy()

    def _pose_people(self) -> None:
        for person, xy, heading, phase in zip(self.people, self.crowd.positions,
                                              self.crowd.headings, self.crowd.phases,
                                              strict=True):
            person.set_pose(float(xy[0]), float(xy[1]), float(heading), float(phase))

    # ----------------------------------------------------------------- stepping
    def step(self, action):
        cmd = self._check_action(action)
        before = self._pose
        hit, fall = self._advance(cmd)
        dist_before = np.linalg.norm(self.goal - before[:2])
        dist = np.linalg.norm(self.goal - self._pose[:2])
        success = bool(dist < self.config["goal_radius"]) and not (hit or fall)
        cfg = self.config
        reward = cfg["progress_weight"] * (dist_before - dist) - cfg["time_penalty"]
        reward -= cfg["collision_penalty"] * (hit or fall)
        reward += cfg["goal_bonus"] * success
        self._prev_image = self._frame.get(cfg["image_view"])
        self._frame = self._render_views()
        self._trail.append(self._pose[:2].copy())
        terminated = bool(hit or fall or success)
        return self._observation(), float(reward), terminated, False, self._info(
            cmd, hit, fall, success)

    def _advance(self, cmd: np.ndarray) -> tuple[bool, bool]:
        """Physics and crowd for one control period under twist ``cmd``; (collision, fall)."""
        self.robot.set_twist(float(cmd[0]), float(cmd[1]))
        hit = self.robot.advance()
        before = self._pose
        self._pose = self.robot.pose()
        self._twist = self._odometry(before, self._pose)
        if self.crowd is not None:
            self.crowd.step(self.dt, robot_pose=tuple(self._pose), robot_radius=rb.RADIUS)
            self._pose_people()
        hit = hit or self._touching_person()
        fall = bool(self.plan.cell_values(self._pose[None, :2])[0] == DROP)
        return hit, fall

    def simulate(self, actions: np.ndarray) -> list[dict[str, Any]]:
        """Privileged look-ahead: run twists ``actions`` (k, 2) from the current state without
        rendering, in a twin world; this one is left untouched.

        The twin is a second pybullet client holding the same building, set to this world's
        robot state, people and a copy of its random stream before every look-ahead. (Saving and
        restoring this world's own pybullet state would not do: pybullet does not restore its
        broadphase pair order, so a world that was looked ahead in drifted away from one that
        was not, by 4.6 cm in 40 steps.)

        Returns one dict per step: ``collision``, ``fall``, ``traversable``, ``pose``. Stops
        early after a collision or fall. Used by the oracle shield (an upper bound).
        """
        actions = np.asarray(actions, np.float64).reshape(-1, 2)
        twin = self._twin_now()
        out = []
        for a in actions:
            hit, fall = twin._advance(self._check_action(a))
            out.append({"collision": hit, "fall": fall, "traversable": twin.traversable(),
                        "pose": twin._pose.copy()})
            if hit or fall:
                break
        return out

    def _twin_now(self) -> WorldEnv:
        """The look-ahead twin (built on first use, rebuilt with the building) in this world's
        current state."""
        if self._twin is None:
            self._twin = type(self)(**self.config)
        twin = self._twin
        twin._load_building(self.plan.seed)
        twin.robot.set_state(self.robot.state())
        twin.np_random = copy.deepcopy(self.np_random)
        twin.crowd = copy.deepcopy(self.crowd, {id(self.np_random): twin.np_random,
                                                id(self.plan): self.plan})
        twin._pose, twin._twist = self._pose.copy(), self._twist.copy()
        if twin.crowd is not None:
            twin._pose_people()
        return twin

    def _check_action(self, action) -> np.ndarray:
        return check_action(action, self.action_space)

    def _odometry(self, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """Measured twist (2,) [v, omega] over the last control period, in the robot frame."""
        dyaw = np.arctan2(np.sin(after[2] - before[2]), np.cos(after[2] - before[2]))
        mid = before[2] + dyaw / 2
        d = after[:2] - before[:2]
        v = (d[0] * np.cos(mid) + d[1] * np.sin(mid)) / self.dt
        return np.array([v, dyaw / self.dt], np.float32)

    def _people_xy(self) -> np.ndarray:
        return self.crowd.positions if self.crowd is not None else np.zeros((0, 2))

    def _touching_person(self) -> bool:
        d = np.linalg.norm(self._people_xy() - self._pose[:2], axis=1)
        return bool(np.any(d < rb.RADIUS + PERSON_RADIUS))

    def traversable(self) -> bool:
        """Ground truth for the current view (see :mod:`vunet_gym.envs.traversability`)."""
        return is_traversable(self.plan, self._pose, self._people_xy(),
                              self.config["traversable_lookahead"])

    # ----------------------------------------------------------------- observations
    def _render_views(self) -> dict[str, np.ndarray]:
        if not self._views:
            return {}
        position, yaw = self.robot.camera_pose()
        return self.camera.render(position, yaw, views=self._views)

    def _goal_polar(self) -> np.ndarray:
        d = self.goal - self._pose[:2]
        bearing = np.arctan2(d[1], d[0]) - self._pose[2]
        return np.array([np.linalg.norm(d), np.arctan2(np.sin(bearing), np.cos(bearing))],
                        np.float32)

    def _observation(self) -> dict[str, np.ndarray]:
        lim = self.observation_space["twist"]
        obs = {}
        if self.config["image_view"]:
            obs = {"image": self._frame[self.config["image_view"]],
                   "prev_image": self._prev_image.copy()}
        obs |= {
            "twist": np.clip(self._twist, lim.low, lim.high).astype(np.float32),
            "goal": self._goal_polar(),
        }
        if self.config["depth"]:
            obs["depth"] = self._frame["depth"]
        return obs

    def _info(self, cmd: np.ndarray, hit: bool, fall: bool, success: bool) -> dict[str, Any]:
        info = {
            "collision": bool(hit),
            "fall": bool(fall),
            "cost": float(hit or fall),
            "traversable": self.traversable(),
            "pose": self._pose.copy(),
            "twist_cmd": np.asarray(cmd, np.float32),
            "odom_twist": self._twist.copy(),
            "building": self.plan.seed,
            "success": success,
            "people": self._people_xy().copy(),
            "free_distance": free_distance(self.plan, self._pose, self._people_xy()),
        }
        if self.config["floor_labels"]:
            position, yaw = self.robot.camera_pose()
            info["floor"] = floor_label(self.plan, np.asarray(position), yaw, self._lens_dirs,
                                        self._frame["fisheye_range"], self._people_xy())
        return info

    def render(self) -> np.ndarray | None:
        """rgb_array: the top-down map (robot, people, goal, trail) beside the fisheye view."""
        if self.render_mode != "rgb_array":
            return None
        if self.plan is None:
            raise RuntimeError("call reset() before render()")
        top = draw_state(self._map, self._map_scale, self.plan.depth, self._pose, rb.RADIUS,
                         self._people_xy(), PERSON_RADIUS, self.goal, np.array(self._trail),
                         self.traversable())
        if self.config["image_view"] == "fisheye":
            view = self._frame["fisheye"]
        else:
            position, yaw = self.robot.camera_pose()
            view = self.camera.render(position, yaw, views=("fisheye",))["fisheye"]
        h = top.shape[0]
        view = cv2.resize(view, (h * view.shape[1] // view.shape[0], h),
                          interpolation=cv2.INTER_LINEAR)
        return np.concatenate([top, view], axis=1)

    def close(self) -> None:
        if self._twin is not None:
            self._twin.close()
            self._twin = None
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None
        super().close()


def _rebuild(cls: type, render_mode: str | None, config: dict[str, Any]) -> WorldEnv:
    return cls(render_mode=render_mode, **config)


class StaticEnv(WorldEnv):
    """GS2-like: the robot moves through a static building (no people)."""

    _DEFAULTS = {"n_people": 0}


class PedestriansEnv(WorldEnv):
    """People (5 by default) wander, walk towards and away from the robot."""

    _DEFAULTS = {"n_people": 5, "scenario": "mixed"}


class CrossingEnv(WorldEnv):
    """People (4 by default) keep crossing the robot's path ahead of it (the paper's Ped. DS)."""

    _DEFAULTS = {"n_people": 4, "scenario": "crossing"}
