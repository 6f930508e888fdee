"""``vunet-gym bench world``: camera frame time vs a naive renderer, and the env.step rate of
the default (kinematic) physics against the 240 Hz dynamic reference, in one run."""

from __future__ import annotations

import time

import numpy as np

from vunet_gym.envs.camera import render_naive_fisheye
from vunet_gym.envs.drivers import Driver
from vunet_gym.envs.world_env import PHYSICS, PedestriansEnv
from vunet_gym.models.cpu import cpu_isa, cpu_model

BENCH_BUILDING = 4  # a furnished building with a drop-off


def bench_world(frames: int = 60, people: int = 5, seed: int = 0) -> dict[str, float]:
    """Measure, in one run, the median fisheye frame time (ms) of ``Camera.render`` and of the
    naive six-face renderer at the same poses, and the env.step rate (steps/s) of each physics
    (``PHYSICS``) with ``people`` walking people and the careful scripted driver; the envs'
    steps are interleaved, so the machine's load hits each alike."""
    envs = {name: PedestriansEnv(n_people=people, buildings=[BENCH_BUILDING], physics=name)
            for name in PHYSICS}
    try:
        drivers = {}
        for name, env in envs.items():
            env.reset(seed=seed)
            drivers[name] = Driver("careful", seed=seed)
        step_s = {name: [] for name in envs}
        fast, naive = [], []
        for _ in range(frames):
            for name, env in envs.items():
                action = drivers[name](env)
                t0 = time.perf_counter()
                _, _, terminated, truncated, _ = env.step(action)
                step_s[name].append(time.perf_counter() - t0)
                if terminated or truncated:
                    env.reset()
            env = envs[PHYSICS[0]]
            position, yaw = env.robot.camera_pose()
            t0 = time.perf_counter()
            env.camera.render(position, yaw, views=("fisheye",))
            fast.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            render_naive_fisheye(env.client, position, yaw)
            naive.append(time.perf_counter() - t0)
        rates = {name: float(len(s) / np.sum(s)) for name, s in step_s.items()}
        return {
            "fisheye_ms": 1000 * float(np.median(fast)),
            "naive_fisheye_ms": 1000 * float(np.median(naive)),
            "speedup": float(np.median(naive) / np.median(fast)),
            "steps_per_s": rates["kinematic"],
            "dynamic_steps_per_s": rates["dynamic"],
            "physics_speedup": rates["kinematic"] / rates["dynamic"],
            "people": people,
            "building": BENCH_BUILDING,
            "frames": frames,
            "cpu": cpu_model(),
            "isa": cpu_isa(),
        }
    finally:
        for env in envs.values():
            env.close()


def format_bench_world(r: dict[str, float]) -> str:
    """The result of :func:`bench_world` for a person."""
    return (f"{r['cpu']} ({r['isa']}), building {r['building']}, {r['people']} people, "
            f"{r['frames']} steps:\n"
            f"  fisheye frame        {r['fisheye_ms']:.1f} ms median (target <= 20)\n"
            f"  naive fisheye frame  {r['naive_fisheye_ms']:.1f} ms median "
            f"(speed-up x{r['speedup']:.1f}, target >= 3)\n"
            f"  env.step, kinematic  {r['steps_per_s']:.1f} steps/s (the default)\n"
            f"  env.step, dynamic    {r['dynamic_steps_per_s']:.1f} steps/s (240 Hz reference)\n"
            f"  kinematic / dynamic  x{r['physics_speedup']:.2f} (target >= 2)")
