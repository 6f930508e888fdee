"""Leaks: clients and memory over many reset/step cycles and env lifetimes."""

import resource

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import vunet_gym  # noqa: F401


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def cycles(env, n, rng):
    for _ in range(n):
        env.reset(seed=int(rng.integers(1 << 30)))
        env.step(rng.uniform(-1, 1, 2).astype(np.float32))


def run_cycles(n: int, buildings) -> float:
    env = gym.make("vunet_gym/Pedestrians-v0", buildings=buildings)
    rng = np.random.default_rng(0)
    try:
        cycles(env, 20, rng)  # warm caches (textures, remap tables, first buildings)
        before = rss_mb()
        cycles(env, n, rng)
        return rss_mb() - before
    finally:
        env.close()


def test_envs_free_their_clients():
    clients = []
    for _ in range(20):
        env = gym.make("vunet_gym/Static-v0", buildings=[3])
        env.reset(seed=0)
        clients.append(env.unwrapped.client)
        env.close()
    assert not any(p.isConnected(c) for c in clients)
    probe = p.connect(p.DIRECT)
    assert probe <= max(clients) + 1, "client ids are reused, so none leaked"
    p.disconnect(probe)


def test_reset_step_cycles_do_not_grow_memory_fast():
    assert run_cycles(100, buildings=[1, 2]) < 50


@pytest.mark.slow
def test_1000_reset_step_cycles_grow_memory_by_less_than_50mb():
    growth = run_cycles(1000, buildings=[1, 2, 3, 4])
    print(f"RSS growth over 1000 reset/step cycles: {growth:.1f} MB")
    assert growth < 50
