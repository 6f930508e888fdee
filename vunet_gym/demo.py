"""``vunet-gym demo``: a scripted teleoperator drives through a crossing scene; video + strip."""

from __future__ import annotations

import os

import numpy as np
from tqdm import tqdm

from vunet_gym.envs.drivers import Driver
from vunet_gym.envs.world_env import CrossingEnv
from vunet_gym.video import strip, write_mp4, write_png

DEMO_BUILDING = 4


def run_demo(out_dir: str = "out/demo", steps: int = 90, seed: int = 0) -> dict[str, object]:
    """Drive ``steps`` control periods with the careful driver among crossing people.

    Writes ``demo.mp4`` (top-down map beside the fisheye view, 3 fps) and ``frames.png`` (every
    sixth fisheye frame with its step, traversability label and people count) to ``out_dir``.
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
    return {"video": video, "frames_png": png, "steps": steps, **events,
            "frame_shape": tuple(np.shape(frames[0]))}
