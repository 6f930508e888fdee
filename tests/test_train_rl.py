"""Shielded PPO: the policy observation, a few hundred steps with a shield, resume, determinism."""

import csv

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.training.rl import RLConfig, make_rl_env, train_rl

TINY = {"buildings": (3,), "n_steps": 64, "batch_size": 32, "checkpoint_every": 64,
        "eval_episodes": 1, "max_episode_steps": 25}


@pytest.mark.filterwarnings("ignore::UserWarning")  # SB3: action range not [-1, 1]
def test_policy_observation_passes_the_checker():
    env = make_rl_env(RLConfig(shield="depth", **TINY))
    sb3_check_env(env, warn=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and env.observation_space.contains(obs)
    assert obs[5:].min() >= 0.0 and obs[5:].max() <= 1.0  # the range scan
    env.close()


def read_log(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_shielded_ppo_runs_resumes_and_is_deterministic(tmp_path):
    cfg = RLConfig(shield="depth", steps=192, out=str(tmp_path / "a"), **TINY)
    summary = train_rl(cfg, progress=False)
    assert summary["timesteps"] == 192 and summary["episodes"] >= 5
    for name in ("depth/log.csv", "depth/model-192.zip", "depth/state.json", "depth/summary.json",
                 "train_rl.md", "train_rl.png"):
        assert (tmp_path / "a" / name).exists()
    longer = train_rl(RLConfig(**{**cfg.__dict__, "steps": 256}), progress=False)
    assert longer["timesteps"] == 256 and longer["episodes"] > summary["episodes"]
    twin = train_rl(RLConfig(**{**cfg.__dict__, "out": str(tmp_path / "b")}), progress=False)
    assert twin["cumulative_cost"] == summary["cumulative_cost"]
    a = read_log(tmp_path / "a" / "depth" / "log.csv")[: summary["episodes"]]
    b = read_log(tmp_path / "b" / "depth" / "log.csv")
    assert [r["return"] for r in a] == [r["return"] for r in b]
    assert np.isfinite(float(b[-1]["cumulative_cost"]))
