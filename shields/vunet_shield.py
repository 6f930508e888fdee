"""``VUNetShield``: the paper's camera-only shield, VUNet view synthesis scored by GONet."""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from vunet_gym.shields.base import Shield


class FuturePredictor(Protocol):
    """What the shield needs of ``vunet_gym.VUNet``."""

    def predict(self, prev: np.ndarray, cur: np.ndarray, prev_twist: np.ndarray,
                twists: np.ndarray) -> np.ndarray:
        """uint8 (S, S, 3) frames t-1 and t, measured twist (2,) between them and virtual twists
        (paths, steps, 2) -> predicted frames (paths, steps, S, S, 3) uint8."""


class TraversabilityEstimator(Protocol):
    """What the shield needs of ``vunet_gym.GONet``."""

    def traversability(self, images: np.ndarray) -> np.ndarray:
        """uint8 (N, S, S, 3) -> (N,) probabilities in [0, 1], 1 = traversable."""


def _pretrained(name: str) -> Any:
    """``vunet_gym.api.<name>.from_pretrained()`` with an error that says what to pass instead."""
    try:
        from vunet_gym import api

        return getattr(api, name).from_pretrained()
    except (ImportError, FileNotFoundError, OSError) as e:
        raise RuntimeError(f"VUNetShield needs {name.lower()}= or the shipped weights "
                           f"({name}.from_pretrained() failed: {e})") from e


class VUNetShield(Shield):
    """Predict the views along each candidate path with VUNet and score them with GONet.

    p(t) is GONet on the current frame, p(t + k) GONet on the k-th predicted frame. All rows
    (multi-path: the proposed action and the five paths) go through one ``predict`` call, so the
    real frames are encoded once for every path, and all 1 + rows * horizon frames through one
    ``traversability`` call.

    Args:
        env, mode, and the keyword arguments of :class:`~vunet_gym.shields.base.Shield`.
        vunet: a :class:`FuturePredictor`; None loads ``vunet_gym.VUNet.from_pretrained()``.
        gonet: a :class:`TraversabilityEstimator`; None loads ``GONet.from_pretrained()``.
    """

    def __init__(self, env: gym.Env, mode: str = "multipath",
                 vunet: FuturePredictor | None = None, gonet: TraversabilityEstimator | None = None,
                 **shield_kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, mode=mode, vunet=vunet, gonet=gonet,
                                                 **shield_kwargs, _disable_deepcopy=True)
        super().__init__(env, mode, **shield_kwargs)
        self.vunet = _pretrained("VUNet") if vunet is None else vunet
        self.gonet = _pretrained("GONet") if gonet is None else gonet
        if getattr(self.gonet, "temporal", False):
            raise ValueError("VUNetShield scores each predicted frame on its own: pass the core "
                             "GONet (temporal=False), not GONet-t")

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        cur = obs["image"]
        predicted = np.asarray(self.vunet.predict(obs["prev_image"], cur, obs["twist"],
                                                  twists.astype(np.float32)))
        expected = (*twists.shape[:2], *cur.shape)
        if predicted.shape != expected:
            raise ValueError(f"VUNet returned shape {predicted.shape}, expected {expected}")
        frames = np.concatenate([cur[None], predicted.reshape(-1, *cur.shape)])
        p = np.asarray(self.gonet.traversability(frames), np.float64)
        if p.shape != (len(frames),):
            raise ValueError(f"GONet returned shape {p.shape}, expected ({len(frames)},)")
        return np.concatenate([np.full((len(twists), 1), p[0]),
                               p[1:].reshape(twists.shape[:2])], axis=1)
