"""``vunet-gym demo``: a shielded teleop episode among crossing people, with the shipped weights.

A reckless scripted teleoperator drives at obstacles and people (and, when held, turns a while
and charges again); the multi-path VUNet shield
predicts the next four frames along the proposed command and five fixed paths (LL, L, C, R, RR),
scores them with GONet and keeps, steers or stops. Outputs:

- ``demo.mp4``: the top-down map beside the fisheye view, the five paths drawn on the floor in
  colour by their predicted traversability (red 0 .. green 1) and the shield's state;
- ``fig7.png``: like the paper's Fig. 7: previous and current images and each path's predicted
  images with their probabilities underneath, at the first intervention;
- ``views.png``: the four camera views and the rgb_array render.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
from tqdm import tqdm

from vunet_gym.envs.camera import VIEWS, project_fisheye
from vunet_gym.envs.robot import CAMERA_HEIGHT
from vunet_gym.envs.world_env import CrossingEnv
from vunet_gym.media import strip, write_mp4, write_png

DEMO_BUILDING = 4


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


def overlay(view: np.ndarray, verdict: dict, steps: int, dt: float) -> np.ndarray:
    """The fisheye view (upscaled) with the five paths coloured by min traversability and the
    shield's state written on it."""
    scale = 3
    img = cv2.resize(view, (view.shape[1] * scale, view.shape[0] * scale),
                     interpolation=cv2.INTER_LINEAR)
    for name, twist, p in zip(verdict["rows"], verdict["twists"], verdict["probabilities"],
                              strict=True):
        if name == "proposed" or not np.all(np.isfinite(p)):
            continue
        q = float(p[1:].min())
        colour = (int(255 * (1 - q)), int(255 * q), 40)
        pts = np.round(path_pixels(twist, steps, dt, view.shape[0], scale)).astype(np.int32)
        cv2.polylines(img, [pts], False, colour, 3, cv2.LINE_AA)
    state = "STOP" if verdict["stop"] else f"steer {verdict['source']}" \
        if verdict["intervened"] else "ok"
    colour = (255, 60, 60) if verdict["stop"] else (255, 200, 0) if verdict["intervened"] \
        else (80, 255, 80)
    cv2.putText(img, f"shield: {state}", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, colour, 2,
                cv2.LINE_AA)
    return img


def fig7(shield, obs: dict, verdict: dict) -> np.ndarray:
    """Previous and current images, then each path's predicted images with p underneath."""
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


def run_demo(out_dir: str = "out/demo", steps: int = 90, seed: int = 0,
             driver: str = "reckless") -> dict[str, object]:
    """Drive ``steps`` control periods with the shielded scripted ``driver``; see the module
    docstring for what is written to ``out_dir``."""
    from vunet_gym.envs.drivers import make_driver
    from vunet_gym.shields import VUNetShield

    os.makedirs(out_dir, exist_ok=True)
    env = CrossingEnv(render_mode="rgb_array", buildings=[DEMO_BUILDING])
    shield = VUNetShield(env, mode="multipath")
    teleop = make_driver(driver, seed)
    frames, figure = [], None
    events = {"collisions": 0, "falls": 0, "goals": 0, "episodes": 1, "interventions": 0,
              "stops": 0}
    try:
        obs, _ = shield.reset(seed=seed)
        views_png = write_png(os.path.join(out_dir, "views.png"), camera_views(env))
        for _ in tqdm(range(steps), desc="demo", unit="step"):
            verdict = shield.assess(teleop(env))
            top = env.render()
            top = top[:, :top.shape[1] - top.shape[0]]  # the map; the fisheye is redrawn below
            view = overlay(obs["image"], verdict, shield.horizon, env.dt)
            view = cv2.resize(view, (top.shape[0], top.shape[0]))
            frames.append(np.concatenate([top, view], axis=1))
            if figure is None and verdict["intervened"]:
                figure = fig7(shield, obs, verdict)
            events["interventions"] += verdict["intervened"]
            events["stops"] += verdict["stop"]
            obs, _, terminated, truncated, info = shield.apply(verdict)
            events["collisions"] += info["collision"]
            events["falls"] += info["fall"]
            events["goals"] += info["success"]
            if terminated or truncated:
                obs, _ = shield.reset()
                events["episodes"] += 1
        if figure is None:
            figure = fig7(shield, obs, shield.assess(np.zeros(2, np.float32)))
    finally:
        env.close()
    video = write_mp4(os.path.join(out_dir, "demo.mp4"), frames, fps=3.0)
    fig = write_png(os.path.join(out_dir, "fig7.png"), figure)
    return {"video": video, "fig7_png": fig, "views_png": views_png, "steps": steps,
            "driver": driver, **events}
