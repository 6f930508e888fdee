"""``vunet-gym bench world``: camera frame time vs a naive renderer, and env.step rate."""

from __future__ import annotations

import time

import numpy as np

from vunet_gym.envs.camera import render_naive_fisheye
from vunet_gym.envs.drivers import Driver
from vunet_gym.envs.world_env import PedestriansEnv

BENCH_BUILDING = 4  # a furnished building with a drop-off


def bench_world(frames: int = 60, people: int = 5, seed: int = 0) -> dict[str, float]:
    """Measure, in one run and at the same poses, the median fisheye frame time (ms) of
    ``Camera.render`` and of the naive six-face renderer, and the env.step rate (steps/s)
    with ``people`` walking people driven by the careful scripted driver."""
    env = PedestriansEnv(n_people=people, buildings=[BENCH_BUILDING])
    try:
        env.reset(seed=seed)
        driver = Driver("careful", seed=seed)
        fast, naive, step_s = [], [], []
        for _ in range(frames):
            action = driver(env)
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            step_s.append(time.perf_counter() - t0)
            position, yaw = env.robot.camera_pose()
            t0 = time.perf_counter()
            env.camera.render(position, yaw, views=("fisheye",))
            fast.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            render_naive_fisheye(env.client, position, yaw)
            naive.append(time.perf_counter() - t0)
            if terminated or truncated:
                env.reset()
        return {
            "fisheye_ms": 1000 * float(np.median(fast)),
            "naive_fisheye_ms": 1000 * float(np.median(naive)),
            "speedup": float(np.median(naive) / np.median(fast)),
            "steps_per_s": float(len(step_s) / np.sum(step_s)),
            "people": people,
            "building": BENCH_BUILDING,
            "frames": frames,
        }
    finally:
        env.close()
