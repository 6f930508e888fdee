"""Safety shields that wrap a Gymnasium environment.

- :class:`VUNetShield`: VUNet-predicted views scored by GONet (the paper's system; "vunet-t":
  scored by the shipped GONet-t);
- :class:`DepthShield`: the Kinect-style depth threshold (the paper's baseline);
- :class:`OracleShield`: privileged ground-truth look-ahead (an upper bound).

All share :class:`Shield` (modes "early_warning" and "multipath", fail safe, ``info["shield"]``).
"""

from typing import Any

import gymnasium as gym
from vunet_gym.shields.base import MODES, Shield
from vunet_gym.shields.decision import multipath_twists, path_names, riskiest_twist
from vunet_gym.shields.depth_shield import DepthShield, fit_depth_threshold
from vunet_gym.shields.oracle_shield import OracleShield
from vunet_gym.shields.vunet_shield import (
    FuturePredictor,
    TraversabilityEstimator,
    VUNetShield,
    vunet_t_shield,
)

SHIELDS = {"vunet": VUNetShield, "vunet-t": vunet_t_shield, "depth": DepthShield,
           "oracle": OracleShield}


def make_shield(name: str, env: gym.Env, **kwargs: Any) -> gym.Env:
    """``env`` wrapped in the shield called ``name`` ("none" returns ``env`` itself)."""
    if name == "none":
        return env
    if name not in SHIELDS:
        raise ValueError(f"shield must be 'none' or one of {tuple(SHIELDS)}, got {name!r}")
    return SHIELDS[name](env, **kwargs)


__all__ = [
    "MODES",
    "SHIELDS",
    "DepthShield",
    "FuturePredictor",
    "OracleShield",
    "Shield",
    "TraversabilityEstimator",
    "VUNetShield",
    "fit_depth_threshold",
    "make_shield",
    "multipath_twists",
    "path_names",
    "riskiest_twist",
    "vunet_t_shield",
]
