"""``vunet-gym demo``: a reckless teleoperator among crossing people under the multi-path shield.

The scene (building ``DEMO_BUILDING``, reset seed ``DEMO_SEED``) starts the robot on open floor in
a room where Crossing-v0's four people keep crossing its path. The default teleoperator is the
closed-loop evaluation's reckless driver: it drives at full speed at the nearest obstacle or
person and, held still, turns on the spot for 1-3 s and charges again. The shield
(``DEMO_SHIELD``: the floor shield, one-shot future floor maps with the shipped weights;
``"vunet"`` predicts frames with VUNet and scores them with FloorNet, ``"vunet-gonet"`` is the
paper's GONet) scores the proposed command, the command at 1/2 and 1/4 speed and five fixed
paths (LL, L, C, R, RR) over the next four periods and each period keeps the command, slows it,
steers into the safest path or stops (and after a held stop creeps on when the real frame
allows). :class:`Commuter` is a goal-directed alternative that ignores people.
The episode ends at the goal, on a collision or fall, or after ``steps`` periods. Outputs:

- ``demo.mp4``: the map around the robot above the time and running counts, beside the fisheye
  view with the five paths drawn on the floor in colour by their predicted traversability
  (red 0 .. green 1) and the shield's state (ok / ALARM / slow / steer X / STOP);
- ``demo.gif``: the same frames at 0.4 scale and 64 colours, for a web page;
- ``fig7.png``: like the paper's Fig. 7, at the first intervention: previous and current images
  and each candidate's predicted images with their probabilities underneath (VUNet shields),
  or the future floor maps with each candidate's footprints and probabilities (floor shield);
- ``views.png``: the four camera views and the rgb_array render.

The scene is one a search over start poses found with open floor ahead, so that the demo shows
the shield acting on the driver rather than a collision at the start.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from vunet_gym.envs import robot as rb
from vunet_gym.envs.camera import VIEWS, project_fisheye
from vunet_gym.envs.planning import geodesic_distance
from vunet_gym.envs.robot import CAMERA_HEIGHT
from vunet_gym.envs.world_env import CrossingEnv
from vunet_gym.media import strip, write_gif, write_mp4, write_png

DEMO_BUILDING = 5
DEMO_SEED = 39
DEMO_GOAL_DISTANCE = (6.0, 10.0)  # metres, the env's goal_distance
DEMO_SHIELD = "floor"
DRIVERS = ("reckless", "commuter", "careful", "noisy")
_ANGLES = np.radians(np.arange(-90, 91, 15))  # robot-frame headings the commuter considers
_REACH = np.arange(0.05, 0.51, 0.05)  # metres along each heading that must be free of walls


class Commuter:
    """A teleoperator who knows the building but ignores people: each period it takes the
    heading (within +-90 deg, 15 deg steps) whose point 0.5 m ahead, reached without touching
    walls or furniture, is closest to the goal by geodesic distance, and drives there at full
    speed (turning almost on the spot when that heading is more than 0.6 rad off). Held still
    (by a shield) for two periods, it turns on the spot for 1-3 s in a random direction and
    then heads for the goal again, as the evaluation's reckless driver does; own seeded
    generator."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self._key: tuple | None = None
        self._field = np.zeros((0, 0))
        self._positions: list[np.ndarray] = []
        self._turn_left, self._omega = 0, 0.0

    def __call__(self, env) -> np.ndarray:
        world = env.unwrapped
        if self._turn_left > 0:
            self._turn_left -= 1
            self._positions = []
            return np.array([0.0, self._omega], np.float32)
        self._positions = (self._positions + [world.pose[:2]])[-3:]
        if len(self._positions) == 3 and np.ptp(np.array(self._positions), axis=0).max() < 0.02:
            self._turn_left = int(self.rng.integers(2, 9))
            self._omega = float(self.rng.choice([-rb.W_MAX, rb.W_MAX]))
            return np.array([0.0, self._omega], np.float32)
        return self._route(env)

    def _route(self, env) -> np.ndarray:
        """[v, omega] along the shortest path to the goal (class docstring)."""
        world = env.unwrapped
        key = (world.plan.seed, tuple(np.round(world.goal, 3)))
        if key != self._key:
            self._key = key
            self._field = geodesic_distance(world.plan, world.goal, rb.RADIUS + 0.05)
        x, y, yaw = world.pose
        heading = yaw + _ANGLES
        pts = np.stack([x + np.cos(heading)[:, None] * _REACH,
                        y + np.sin(heading)[:, None] * _REACH], axis=-1)
        clear = world.plan.free_clearance(pts.reshape(-1, 2)) >= rb.RADIUS + 0.03
        rows, cols = world.plan.cells(pts[:, -1])
        togo = np.where(clear.reshape(pts.shape[:2]).all(axis=1), self._field[rows, cols], np.inf)
        if not np.isfinite(togo).any():
            return np.array([0.0, rb.W_MAX], np.float32)
        best = float(_ANGLES[int(np.argmin(togo + 0.05 * np.abs(_ANGLES)))])
        if abs(best) > 0.6:
            return np.array([0.1, np.sign(best) * rb.W_MAX], np.float32)
        return np.array([rb.V_MAX, np.clip(1.5 * best, -rb.W_MAX, rb.W_MAX)], np.float32)


def make_teleop(driver: str, seed: int) -> Callable[[Any], np.ndarray]:
    """The demo's teleoperator ``driver`` (one of ``DRIVERS``), seeded: ``teleop(env)`` returns
    [v m/s, omega rad/s]; "reckless" is the closed-loop evaluation's persistent one."""
    from vunet_gym.envs.drivers import make_driver

    if driver not in DRIVERS:
        raise ValueError(f"driver must be one of {DRIVERS}, got {driver!r}")
    return Commuter(seed) if driver == "commuter" else make_driver(driver, seed)


def shield_state(verdict: dict, paths: tuple[str, ...]) -> str:
    """What the multi-path shield does with a verdict, ``paths`` its path names: "STOP",
    "steer <path>", or the slowed proposal it drives ("slow 1/2", "slow 1/4", "creep",
    "probe") when it changes the command; "ALARM" when it passes (or already holds) a flagged
    command; else "ok"."""
    if verdict["intervened"]:
        if verdict["stop"]:
            return "STOP"
        return f"steer {verdict['source']}" if verdict["source"] in paths else verdict["source"]
    return "ALARM" if verdict["alarm"] else "ok"


_STATE_COLOURS = {"STOP": (255, 60, 60), "steer": (255, 200, 0), "slow": (0, 220, 255),
                  "creep": (0, 220, 255), "probe": (0, 220, 255), "ALARM": (255, 140, 0),
                  "ok": (80, 255, 80)}


def camera_views(env) -> np.ndarray:
    """(H, W, 3) uint8 figure: the four camera views at the robot's pose, labelled, above the
    rgb_array render (top-down map beside the fisheye)."""
    world = env.unwrapped
    position, yaw = world.robot.camera_pose()
    views = world.camera.render(position, yaw, views=VIEWS)
    depth = views["depth"]
    scaled = np.clip(depth / 4.5 * 255, 0, 255).astype(np.uint8)
    coloured = cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    coloured[depth == 0] = 0
    height = 192
    tiles = []
    for name in ("fisheye", "dual_fisheye", "equirect"):
        img = views[name]
        tiles.append((name, cv2.resize(img, (height * img.shape[1] // img.shape[0], height),
                                       interpolation=cv2.INTER_NEAREST)))
    tiles.append(("depth (0.5-4.5 m, black = invalid)",
                  cv2.resize(coloured, (height * 4 // 3, height), interpolation=cv2.INTER_NEAREST)))
    rows = []
    for pair in (tiles[:2], tiles[2:]):
        row = np.concatenate([t for _, t in pair], axis=1)
        x = 0
        for name, tile in pair:
            cv2.putText(row, name, (x + 4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                        cv2.LINE_AA)
            x += tile.shape[1]
        rows.append(row)
    render = env.render()
    width = max(r.shape[1] for r in rows + [render])
    pad = [np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0)), constant_values=255)
           for r in rows + [render]]
    return np.concatenate(pad, axis=0)


def path_pixels(twist: np.ndarray, steps: int, dt: float, size: int, scale: float) -> np.ndarray:
    """Fisheye pixels (n, 2) of the floor under the robot's centre along a twist held for
    ``steps`` periods of ``dt`` s (unicycle model), in an image of ``size * scale`` px."""
    t = np.linspace(0.15, steps * dt, 24)
    v, w = float(twist[0]), float(twist[1])
    if abs(w) < 1e-6:
        x, y = v * t, np.zeros_like(t)
    else:
        x, y = v / w * np.sin(w * t), v / w * (1 - np.cos(w * t))
    dirs = np.stack([x, y, np.full_like(t, -CAMERA_HEIGHT)], axis=1)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return project_fisheye(dirs, size) * scale


def overlay(view: np.ndarray, verdict: dict, paths: tuple[str, ...], steps: int,
            dt: float) -> np.ndarray:
    """The fisheye view (upscaled 3x) with the ``paths`` coloured by their minimum predicted
    traversability and the shield's state (:func:`shield_state`) written on it."""
    scale = 3
    img = cv2.resize(view, (view.shape[1] * scale, view.shape[0] * scale),
                     interpolation=cv2.INTER_LINEAR)
    for name, twist, p, scored in zip(verdict["rows"], verdict["twists"],
                                      verdict["probabilities"], verdict["scored"], strict=True):
        if name not in paths or not scored.all():
            continue
        q = float(p[1:].min())
        colour = (int(255 * (1 - q)), int(255 * q), 40)
        pts = np.round(path_pixels(twist, steps, dt, view.shape[0], scale)).astype(np.int32)
        cv2.polylines(img, [pts], False, colour, 3, cv2.LINE_AA)
    state = shield_state(verdict, paths)
    cv2.putText(img, f"shield: {state}", (10, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2,
                _STATE_COLOURS[state.split()[0]], 3, cv2.LINE_AA)
    return img


def fig7(shield, obs: dict, verdict: dict) -> np.ndarray:
    """Previous and current images, then each path's predicted images with p underneath (a
    VUNet shield), or the future floor maps with each row's footprints (the floor shield)."""
    if not hasattr(shield, "vunet"):
        return floor_figure(shield, obs, verdict)
    rows, twists = shield.candidates(verdict["proposed"])
    pred = shield.vunet.predict(obs["prev_image"], obs["image"], obs["twist"],
                                twists.astype(np.float32))
    images = [obs["prev_image"], obs["image"]] + [np.zeros_like(obs["image"])] * (pred.shape[1] - 2)
    labels = ["previous", f"current p={verdict['probabilities'][0, 0]:.2f}"] + [""] * (
        pred.shape[1] - 2)
    for r, name in enumerate(rows):
        for k in range(pred.shape[1]):
            images.append(pred[r, k])
            labels.append(f"{name} t+{k + 1} p={verdict['probabilities'][r, k + 1]:.2f}")
    return strip(images, pred.shape[1], labels)


def floor_figure(shield, obs: dict, verdict: dict) -> np.ndarray:
    """Previous and current images and the floor maps now and 1 .. H periods ahead (red 0 ..
    green 1 over the current image); then one row per candidate: its footprint of each period
    outlined in white on that map, with p underneath."""
    from vunet_gym.models.footprint import path_masks

    maps = shield.floornet.future(obs["prev_image"], obs["image"], obs["twist"])[0]
    steps = shield.horizon + 1
    cur = obs["image"].astype(np.float32)

    def tint(m: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        colour = np.stack([255 * (1 - m), 255 * m, np.zeros_like(m)], axis=-1)
        out = 0.5 * cur + 0.5 * colour
        if mask is not None:
            out[mask] = (255, 255, 255)
        return out.astype(np.uint8)

    images = [obs["prev_image"], obs["image"]] + [tint(maps[k]) for k in range(steps)]
    labels = ["previous", "current"] + [f"floor t+{k}" for k in range(steps)]
    rows, twists = shield.candidates(verdict["proposed"])
    footprints = path_masks(twists[:, 0], steps, lookahead=shield.lookaheads(twists[:, 0]),
                            margin=shield.margins(twists[:, 0]))
    for r, (name, masks) in enumerate(zip(rows, footprints, strict=True)):
        edges = [m & ~cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
                 for m in masks]
        images += [np.zeros_like(obs["image"])] * 2 + [tint(maps[k], edges[k])
                                                        for k in range(steps)]
        labels += [name, ""] + [f"p={verdict['probabilities'][r, k]:.2f}" for k in range(steps)]
    return strip(images, steps + 2, labels)


def map_window(top: np.ndarray, env, size: tuple[int, int], span: float = 6.0) -> np.ndarray:
    """The part of the top-down map ``top`` (H, W, 3) around the robot, ``span`` m high (at most
    the building's depth) and as wide as ``size`` (width, height px) says, kept inside the map
    and resized to ``size``."""
    h, w = top.shape[:2]
    scale = h / env.plan.depth  # px per metre
    wh = min(h, int(round(span * scale)))
    ww = min(w, int(round(wh * size[0] / size[1])))
    x, y = env.pose[0] * scale, (env.plan.depth - env.pose[1]) * scale
    r0 = int(np.clip(round(y - wh / 2), 0, h - wh))
    c0 = int(np.clip(round(x - ww / 2), 0, w - ww))
    return cv2.resize(top[r0:r0 + wh, c0:c0 + ww], size, interpolation=cv2.INTER_AREA)


def frame(shield, obs: dict, verdict: dict, counts: dict[str, float]) -> np.ndarray:
    """(H, W, 3) uint8 video frame: the map around the robot (:func:`map_window`) above the time
    and running counts, beside the fisheye view with the paths and the shield's state
    (:func:`overlay`)."""
    env = shield.unwrapped
    top = env.render()
    h, banner = top.shape[0], 52
    panel = np.full((h, 5 * h // 4, 3), 255, np.uint8)
    panel[:h - banner] = map_window(top[:, :top.shape[1] - h], env, (panel.shape[1], h - banner))
    lines = (f"{counts['seconds']:4.1f} s  {counts['distance_m']:4.1f} m driven",
             f"steers {counts['steers']}  slows {counts['slows']}  stops {counts['stops']}")
    for i, line in enumerate(lines):
        cv2.putText(panel, line, (6, h - banner + 22 + 24 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                    (20, 20, 20), 2, cv2.LINE_AA)
    view = overlay(obs["image"], verdict, shield.path_names, shield.horizon, env.dt)
    view = cv2.resize(view, (h, h), interpolation=cv2.INTER_AREA)
    return np.concatenate([panel, view], axis=1)


def run_demo(out_dir: str = "out/demo", steps: int = 60, seed: int = DEMO_SEED,
             driver: str = "reckless", building: int = DEMO_BUILDING,
             shield_name: str = DEMO_SHIELD, threads: int = 1) -> dict[str, object]:
    """Drive one episode of at most ``steps`` control periods (1/3 s) with ``driver`` (one of
    ``DRIVERS``) under the multi-path shield ``shield_name`` (a ``make_shield`` name) in
    ``building`` from reset ``seed``; see the module docstring for what is written to
    ``out_dir``. Returns the output paths and the episode's counts: ``steers`` + ``slows`` +
    ``stops`` = ``interventions`` (periods whose command the shield changed; slows include
    creeping on after a held stop), ``alarms`` (periods whose proposed command scored below
    p_min somewhere in the next four periods), ``collisions``, ``falls``, ``goals``,
    ``distance_m`` driven, ``seconds`` simulated and ``end`` ("goal", "collision", "fall" or
    "steps"). The nets run on ``threads`` torch intra-op threads (restored afterwards): on two
    cores that other jobs share, two threads made each decision several times slower than
    one."""
    import torch

    from vunet_gym.shields import make_shield

    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    os.makedirs(out_dir, exist_ok=True)
    env = CrossingEnv(render_mode="rgb_array", buildings=[building],
                      goal_distance=DEMO_GOAL_DISTANCE)
    shield = make_shield(shield_name, env, mode="multipath")
    teleop = make_teleop(driver, seed)
    frames, figure = [], None
    counts: dict[str, float] = dict.fromkeys(
        ("steers", "slows", "stops", "interventions", "alarms", "collisions", "falls", "goals"), 0)
    counts |= {"distance_m": 0.0, "seconds": 0.0}
    end = "steps"
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        obs, _ = shield.reset(seed=seed)
        views_png = write_png(os.path.join(out_dir, "views.png"), camera_views(env))
        for step in tqdm(range(steps), desc="demo", unit="step"):
            verdict = shield.assess(teleop(env))
            state = shield_state(verdict, shield.path_names)
            kind = "stops" if state == "STOP" else "steers" if state.startswith("steer") \
                else "slows" if verdict["intervened"] else None
            if kind:
                counts[kind] += 1
            counts["interventions"] += verdict["intervened"]
            counts["alarms"] += verdict["alarm"]
            frames.append(frame(shield, obs, verdict, counts))
            if figure is None and verdict["intervened"]:
                figure = fig7(shield, obs, verdict)
            before = env.pose
            obs, _, terminated, _, info = shield.apply(verdict)
            counts["distance_m"] += float(np.hypot(*(env.pose[:2] - before[:2])))
            counts["seconds"] = (step + 1) * env.dt
            counts["collisions"] += info["collision"]
            counts["falls"] += info["fall"]
            counts["goals"] += info["success"]
            if terminated:
                end = "collision" if info["collision"] else "fall" if info["fall"] else "goal"
                break
        if figure is None:
            figure = fig7(shield, obs, shield.assess(np.zeros(2, np.float32)))
    finally:
        env.close()
        torch.set_num_threads(torch_threads)
    video = write_mp4(os.path.join(out_dir, "demo.mp4"), frames, fps=3.0)
    small = [cv2.resize(f, None, fx=0.4, fy=0.4, interpolation=cv2.INTER_AREA) for f in frames]
    gif = write_gif(os.path.join(out_dir, "demo.gif"), small, fps=3.0, colours=64)
    fig = write_png(os.path.join(out_dir, "fig7.png"), figure)
    return {"video": video, "gif": gif, "fig7_png": fig, "views_png": views_png,
            "steps": len(frames), "driver": driver, "building": building, "seed": seed,
            "shield": shield_name, "end": end, **counts}
