"""Safety shields that wrap a Gymnasium environment.

- :class:`FloorShield` ("floor", the default): one FloorNet pass maps the floor now and 4
  periods ahead; each candidate path is scored on its own footprints by geometry;
- :class:`VUNetShield`: VUNet-predicted views scored by FloorNet's floor maps over each path's
  footprint ("vunet") or by GONet ("vunet-gonet", the paper's system);
- :class:`DepthShield` ("depth"): the Kinect-style depth threshold (the paper's baseline);
- :class:`OracleShield` ("oracle"): privileged ground-truth look-ahead (an upper bound);
- :class:`VecShield` / :class:`VectorShield`: one shield over every sub-env of a
  Stable-Baselines3 ``VecEnv`` / a Gymnasium ``VectorEnv``, FloorNet batched over them.

All share :class:`Shield` (modes "early_warning" and "multipath", fail safe, ``info["shield"]``);
``make_shield(name, env)`` builds one by name (``SHIELDS``). Names load on first use, so
``vunet_gym.shields.decision`` (plain NumPy) imports without pybullet or torch.
"""

from importlib import import_module
from typing import Any

_EXPORTS = {
    "MODES": "base", "PredictionError": "base", "Shield": "base",
    "multipath_twists": "decision", "path_names": "decision", "riskiest_twist": "decision",
    "DepthShield": "depth_shield", "fit_depth_threshold": "depth_shield",
    "OracleShield": "oracle_shield", "FloorShield": "floor_shield",
    "FutureFloorEstimator": "floor_shield",
    "FuturePredictor": "vunet_shield", "TraversabilityEstimator": "vunet_shield",
    "VUNetShield": "vunet_shield", "vunet_gonet_shield": "vunet_shield",
    "FloorEstimator": "floor_scores",
    "SHIELDS": "registry", "make_shield": "registry", "make_shielded_env": "registry",
    "VecShield": "vector", "VectorShield": "vector",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'vunet_gym.shields' has no attribute {name!r}")
    return getattr(import_module(f"vunet_gym.shields.{_EXPORTS[name]}"), name)


def __dir__() -> list[str]:
    return __all__
