"""Leaks: clients and memory over many reset/step cycles and env lifetimes."""

import gc
import resource

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import vunet_gym  # noqa: F401


def rss_mb() -> float:
    gc.collect()  # count leaks, not garbage awaiting the cycle collector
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


# RSS growth over the 100 cycles, measured (AMD EPYC, 2 shared cores): 0.22-0.23 MB in four
# separate processes, 0.12-0.88 MB in ten pytest runs of this file (allocator noise). Bound:
# 3x the largest (0.9 MB) + 1.3 MB slack = 4 MB. Keeping two 128 px frames (96 KB) per reset
# measured 4.7 MB and fails it, four 17.5 MB; one (4.8 MB in all) stayed at 0.22 MB, held in
# the heap's free memory: RSS sees a leak only past a few MB. The old bound, 50 MB, let
# leaks up to ~500 KB per cycle through.
GROWTH_MAX_MEASURED_MB = 0.9
CYCLE_BOUND_MB = 3 * GROWTH_MAX_MEASURED_MB + 1.3


def test_reset_step_cycles_do_not_grow_memory_fast():
    growth = run_cycles(100, buildings=[1, 2])
    print(f"RSS growth over 100 reset/step cycles: {growth:.2f} MB")
    assert growth < CYCLE_BOUND_MB


@pytest.mark.slow
def test_1000_reset_step_cycles_do_not_grow_memory():
    # measured -0.53 MB in two runs (310 s each); the same 4 MB bound over 10x the cycles
    growth = run_cycles(1000, buildings=[1, 2, 3, 4])
    print(f"RSS growth over 1000 reset/step cycles: {growth:.2f} MB")
    assert growth < CYCLE_BOUND_MB
