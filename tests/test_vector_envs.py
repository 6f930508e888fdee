"""VUNetShield envs (shipped weights) in subprocess vector envs under every start method.

Each case runs this file as a script in a fresh interpreter under a hard timeout: a worker that
deadlocks (as forked workers did once the parent had run torch) fails the test instead of
hanging the run."""

import os
import signal
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.shields import VUNetShield

TIMEOUT = 120  # seconds per case; a healthy one took 9-20 s on 2 busy cores
ACTIONS = np.array([[0.3, 0.0], [0.2, 0.5]], np.float32)


def make_shielded() -> gym.Env:
    """Crossing-v0 (building 3, 5-step episodes) in an early-warning VUNetShield (one scored
    row: cheap) with the shipped weights; module level, so that spawn and forkserver workers can
    unpickle it."""
    return VUNetShield(gym.make("vunet_gym/Crossing-v0", buildings=[3], max_episode_steps=5),
                       mode="early_warning")


def rollout(kind: str, method: str) -> None:
    """Two shielded sub-envs in a ``kind`` ("gymnasium": AsyncVectorEnv, "sb3": SubprocVecEnv)
    vector env started with ``method``: reset, step twice, check every sub-env's
    ``info["shield"]``."""
    if kind == "gymnasium":  # builds a dummy env in this process first, as it does
        venv = gym.vector.AsyncVectorEnv([make_shielded] * 2, context=method)
        try:
            venv.reset(seed=0)
            for _ in range(2):
                info = venv.step(ACTIONS)[4]
                assert info["_shield"].all() and info["shield"]["executed"].shape == (2, 2)
        finally:
            venv.close()
    else:
        from stable_baselines3.common.vec_env import SubprocVecEnv

        make_shielded().close()  # a training script's probe env: torch has run here
        venv = SubprocVecEnv([make_shielded] * 2, start_method=method)
        try:
            venv.seed(0)
            venv.reset()
            for _ in range(2):
                infos = venv.step(ACTIONS)[3]
                assert all("executed" in info["shield"] for info in infos)
        finally:
            venv.close()


@pytest.mark.parametrize("kind, method", [
    ("gymnasium", "fork"),  # Gymnasium's default on Linux: the case that hung
    ("sb3", "fork"),
    ("sb3", "forkserver"),  # SB3's default on Linux
    pytest.param("gymnasium", "forkserver", marks=pytest.mark.slow),
    pytest.param("gymnasium", "spawn", marks=pytest.mark.slow),
    pytest.param("sb3", "spawn", marks=pytest.mark.slow),
])
def test_shielded_vector_env(kind, method):
    # fork: the parent runs torch on 2 threads (its OpenMP pool is what hung forked workers);
    # spawn and forkserver workers start afresh: one thread each, not 2 x 2 on a small machine
    env = {**os.environ, "OMP_NUM_THREADS": "2" if method == "fork" else "1"}
    proc = subprocess.Popen([sys.executable, __file__, kind, method], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    try:
        out = proc.communicate(timeout=TIMEOUT)[0]
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the script and its workers
        proc.communicate()
        pytest.fail(f"{kind} vector env with start method {method!r}: no answer in {TIMEOUT} s")
    assert proc.returncode == 0, out[-4000:]


if __name__ == "__main__":
    rollout(*sys.argv[1:])
