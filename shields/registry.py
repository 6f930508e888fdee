"""Shields by name, and the scenario env wrapped in one (what the CLI, evaluation, RL and teleop
build)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from vunet_gym.envs.registration import SCENARIOS
from vunet_gym.shields.depth_shield import DepthShield
from vunet_gym.shields.floor_shield import FLOOR_P_MIN, FloorShield
from vunet_gym.shields.oracle_shield import OracleShield
from vunet_gym.shields.vunet_shield import VUNetShield, vunet_gonet_shield

SHIELDS = {"floor": FloorShield, "vunet": VUNetShield, "vunet-gonet": vunet_gonet_shield,
           "depth": DepthShield, "oracle": OracleShield}
"""floor (the default): one-shot future floor maps + footprint geometry; vunet: FloorNet's maps
of the real frames moved along VUNet's grids + footprints; vunet-gonet: VUNet + GONet (the
paper); depth: the Kinect-style depth threshold; oracle: privileged ground-truth look-ahead.
Each builds on the shipped weights (GONet-t's do not ship: pass ``vunet-gym train gonet-t``'s
as ``VUNetShield(env, gonet=GONet.from_pretrained(path))``)."""


CAMERA_FREE = ("none", "depth", "oracle")
"""The shields (and "none") that read no camera image: depth and privileged state only."""

PAPER_P_MIN = 0.5  # the paper's threshold: every shield's but FloorShield's default


def default_p_min(name: str, mode: str = "multipath") -> float:
    """The traversable-probability threshold shield ``name`` runs at in ``mode`` when none is
    given."""
    return FLOOR_P_MIN[mode] if name == "floor" else PAPER_P_MIN


def make_shield(name: str, env: gym.Env, **kwargs: Any) -> gym.Env:
    """``env`` wrapped in the shield called ``name`` ("none" returns ``env`` itself)."""
    if name == "none":
        return env
    if name not in SHIELDS:
        raise ValueError(f"shield must be 'none' or one of {tuple(SHIELDS)}, got {name!r}")
    return SHIELDS[name](env, **kwargs)


def make_shielded_env(scenario: str, shield: str, max_steps: int, buildings: list[int],
                      shield_kwargs: dict[str, Any], depth: bool | None = None,
                      render_mode: str | None = None, **env_config: Any) -> gym.Env:
    """The ``scenario`` env (a key of ``SCENARIOS``) on ``buildings``, episodes of at most
    ``max_steps`` periods, wrapped in ``shield``; the depth observation is on for the depth
    shield unless ``depth`` says otherwise; ``env_config`` overrides more env keys."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {tuple(SCENARIOS)}, got {scenario!r}")
    env = gym.make(SCENARIOS[scenario], buildings=buildings,
                   depth=shield == "depth" if depth is None else depth,
                   max_episode_steps=max_steps, render_mode=render_mode, **env_config)
    return make_shield(shield, env, **shield_kwargs)
