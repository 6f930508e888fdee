"""``vunet-gym demo``: a scripted teleoperator drives through a crossing scene; video + strip."""

from __future__ import annotations

import os

import cv2
import numpy as np
from tqdm import tqdm

from vunet_gym.envs.camera import VIEWS
from vunet_gym.envs.drivers import Driver
from vunet_gym.envs.world_env import CrossingEnv
from vunet_gym.video import strip, write_mp4, write_png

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


def run_demo(out_dir: str = "out/demo", steps: int = 90, seed: int = 0) -> dict[str, object]:
    """Drive ``steps`` control periods with the careful driver among crossing people.

    Writes ``demo.mp4`` (top-down map beside the fisheye view, 3 fps), ``frames.png`` (every
    sixth fisheye frame with its step and traversability label) and ``views.png`` (the four
    camera views and the rgb_array render, at step 12) to ``out_dir``.
    """
    os.makedirs(out_dir, exist_ok=True)
    env = CrossingEnv(render_mode="rgb_array", buildings=[DEMO_BUILDING])
    driver = Driver("careful", seed=seed)
    frames, views, labels = [], [], []
    events = {"collisions": 0, "falls": 0, "goals": 0, "episodes": 1}
    try:
        obs, info = env.reset(seed=seed)
        for t in tqdm(range(steps), desc="demo", unit="step"):
            frames.append(env.render())
            if t == min(12, steps - 1):
                views_png = write_png(os.path.join(out_dir, "views.png"), camera_views(env))
            if t % 6 == 0:
                views.append(obs["image"])
                labels.append(f"t={t} {'go' if info['traversable'] else 'NO-GO'}")
            obs, _, terminated, truncated, info = env.step(driver(env))
            events["collisions"] += info["collision"]
            events["falls"] += info["fall"]
            events["goals"] += info["success"]
            if terminated or truncated:
                obs, info = env.reset()
                events["episodes"] += 1
    finally:
        env.close()
    video = write_mp4(os.path.join(out_dir, "demo.mp4"), frames, fps=3.0)
    png = write_png(os.path.join(out_dir, "frames.png"), strip(views, 5, labels))
    return {"video": video, "frames_png": png, "views_png": views_png, "steps": steps, **events,
            "frame_shape": tuple(np.shape(frames[0]))}
