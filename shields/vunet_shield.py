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

    # GONet-t (``temporal`` True) is called through ``sequences`` instead, as
    # ``vunet_gym.GONet.sequences``: uint8 (B, T, S, S, 3) and an LSTM state -> ((B, T), state).


def _pretrained(name: str, weights: str | None = None) -> Any:
    """``vunet_gym.api.<name>.from_pretrained()`` (of the shipped ``weights`` file stem, None =
    the default) with an error that says what to pass instead."""
    try:
        from vunet_gym.models import pretrained as api

        path = None if weights is None else api.shipped_weights(weights)
        return getattr(api, name).from_pretrained(path)
    except (ImportError, FileNotFoundError, OSError) as e:
        raise RuntimeError(f"VUNetShield needs {name.lower()}= or the shipped weights "
                           f"({name}.from_pretrained() failed: {e})") from e


class VUNetShield(Shield):
    """Predict the views along each candidate path with VUNet and score them with GONet.

    p(t) is GONet on the current frame, p(t + k) GONet on the k-th predicted frame. With GONet-t
    (``gonet.temporal``) the LSTM runs over the real frames of the episode and each path's
    predictions continue from the state after the current one. All rows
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
        self.temporal = bool(getattr(self.gonet, "temporal", False))
        self._lstm: Any = None  # GONet-t: (state after the current frame, p(t)), None = stale
        self._lstm_state: Any = None  # GONet-t: the state after the previous real frame

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._lstm = self._lstm_state = None
        return super().reset(seed=seed, options=options)

    def apply(self, verdict: dict[str, Any]):
        if self._lstm is not None:  # the real frame scored for this verdict becomes the past
            self._lstm_state, self._lstm = self._lstm[0], None
        return super().apply(verdict)

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        cur = obs["image"]
        predicted = np.asarray(self.vunet.predict(obs["prev_image"], cur, obs["twist"],
                                                  twists.astype(np.float32)))
        expected = (*twists.shape[:2], *cur.shape)
        if predicted.shape != expected:
            raise ValueError(f"VUNet returned shape {predicted.shape}, expected {expected}")
        if self.temporal:
            return self._temporal_probabilities(cur, predicted)
        frames = np.concatenate([cur[None], predicted.reshape(-1, *cur.shape)])
        p = np.asarray(self.gonet.traversability(frames), np.float64)
        if p.shape != (len(frames),):
            raise ValueError(f"GONet returned shape {p.shape}, expected ({len(frames)},)")
        return np.concatenate([np.full((len(twists), 1), p[0]),
                               p[1:].reshape(twists.shape[:2])], axis=1)

    def _temporal_probabilities(self, cur: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """GONet-t as in the authors' node: the LSTM state carried over the real frames scores
        the current frame (once per real step, however often it is assessed); each path's
        predictions continue from the state after it."""
        if self._lstm is None:
            p_now, state = self.gonet.sequences(cur[None, None], self._lstm_state)
            self._lstm = (state, float(p_now[0, 0]))
        state, p_now = self._lstm
        p, _ = self.gonet.sequences(predicted, state)
        return np.concatenate([np.full((len(predicted), 1), p_now), p], axis=1)


def vunet_t_shield(env: gym.Env, mode: str = "multipath",
                   gonet: TraversabilityEstimator | None = None, **kwargs: Any) -> VUNetShield:
    """A :class:`VUNetShield` scored by GONet-t, by default the shipped one
    (``vunet-gym train gonet-t``)."""
    return VUNetShield(env, mode, gonet=gonet or _pretrained("GONet", "gonet-t"), **kwargs)
