"""``VUNetShield``: the camera-only shield, VUNet view synthesis scored by FloorNet's dense
floor maps over each path's footprint (the default) or, as in the paper, by GONet.

Subprocesses: after ``os.fork`` torch runs one intra-op thread in the child (a hook this module
registers on import). PyTorch's OpenMP runtime (GNU libgomp) is not fork-safe: once the parent has
run a parallel op (loading the weights is one), a forked child's first parallel op waits forever
for the parent's pool threads, which the child does not have. So Gymnasium's AsyncVectorEnv and
SB3's SubprocVecEnv work under every start method (fork, forkserver, spawn), one thread per
worker, as torch's DataLoader workers run; the parent must have imported this module (any use of
``VUNetShield`` or ``make_shield`` in it does) before it forks.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from vunet_gym.models.footprint import footprint_scores, swept_masks
from vunet_gym.shields.base import Entry, PredictionError, Shield
from vunet_gym.shields.floor_scores import FloorEstimator, floor_probabilities, map_probabilities

ESTIMATORS = ("floornet", "gonet")
MAPS = ("grid", "frames")
"""How FloorNet reaches the future views: "grid" (the real frames' maps moved along VUNet's
grids, one FloorNet pass per real frame) or "frames" (FloorNet on VUNet's predicted frames)."""


def _one_torch_thread() -> None:
    """In a forked child: one torch intra-op thread, before any op (module docstring)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


os.register_at_fork(after_in_child=_one_torch_thread)


class FuturePredictor(Protocol):
    """What the shield needs of ``vunet_gym.VUNet``."""

    image_size: int  # side S of the square frames it takes, px

    def predict(self, prev: np.ndarray, cur: np.ndarray, prev_twist: np.ndarray,
                twists: np.ndarray) -> np.ndarray:
        """uint8 (S, S, 3) frames t-1 and t, measured twist (2,) between them and virtual twists
        (paths, steps, 2) -> predicted frames (paths, steps, S, S, 3) uint8."""


class TraversabilityEstimator(Protocol):
    """What the shield needs of ``vunet_gym.GONet``."""

    image_size: int  # side S of the square frames it takes, px

    def traversability(self, images: np.ndarray) -> np.ndarray:
        """uint8 (N, S, S, 3) -> (N,) probabilities in [0, 1], 1 = traversable."""

    # GONet-t (``temporal`` True) is called through ``sequences`` instead, as
    # ``vunet_gym.GONet.sequences``: uint8 (B, T, S, S, 3) and an LSTM state -> ((B, T), state).


def _pretrained(name: str, weights: str | None = None) -> Any:
    """``vunet_gym.api.<name>.from_pretrained()`` (of the shipped ``weights`` file stem, or of
    a ``.safetensors`` file of that path; None = the default) on this machine's runtime
    (``vunet_gym.models.runtime.choose_runtime``), with an error that says what to pass
    instead."""
    try:
        from vunet_gym.models import pretrained as api
        from vunet_gym.models.runtime import choose_runtime, on_runtime

        runtime = choose_runtime()
        path = (None if weights is None else weights if weights.endswith(".safetensors")
                else api.shipped_weights(weights))
        net = getattr(api, name).from_pretrained(path, precision=runtime.precision)
        return net if name == "VUNet" else on_runtime(net, runtime)
    except (ImportError, FileNotFoundError, OSError) as e:
        raise RuntimeError(f"VUNetShield needs {name.lower()}= or the shipped weights "
                           f"({name}.from_pretrained() failed: {e})") from e


class VUNetShield(Shield):
    """Predict the views along each candidate path with VUNet and score them.

    ``estimator="floornet"`` (the default): FloorNet's drivable-floor maps of the future views,
    scored on the floor the robot sweeps next along the row
    (:mod:`vunet_gym.shields.floor_scores`): p(t) differs by row, and what lies beside a path
    does not count. With ``maps="grid"`` (the default) FloorNet segments the real frames t-1
    and t only and VUNet moves their maps as it moves the frames (``VUNet.move_maps``: the
    better of the two ways on the test buildings' future floor labels); ``maps="frames"``
    runs FloorNet on each predicted frame. ``estimator="gonet"`` (the paper's):
    p(t) is GONet on the current frame, p(t + k) GONet on the k-th predicted frame. With GONet-t
    (``gonet.temporal``) the LSTM runs over the real frames of the episode and each path's
    predictions continue from the state after the current one (no GONet-t weights ship: ``vunet-gym
    train gonet-t`` makes them, ``gonet=GONet.from_pretrained(path)`` passes them). All rows
    (multi-path: the proposed action and the five paths) go through one ``predict`` call, so the
    real frames are encoded once for every path, and all rows * horizon predicted frames through
    one ``traversability`` (or ``floor``) call. Decisions are lazy (``lazy_paths``, see
    :mod:`vunet_gym.shields.base`): p(t) comes from the real frame alone (scored once per frame),
    and only the rows a decision reads are rolled out.

    The env must give ``image`` and ``prev_image`` uint8 (S, S, 3), S the models' ``image_size``
    (the fisheye view: ``image_view="fisheye"``, ``image_size=S``), and ``twist`` (2,) float.

    Args:
        env, mode, and the keyword arguments of :class:`~vunet_gym.shields.base.Shield`.
        vunet: a :class:`FuturePredictor`; None loads ``vunet_gym.VUNet.from_pretrained()``.
        estimator: "floornet" or "gonet"; None = "gonet" if ``gonet`` is given, else
            "floornet".
        floornet: a :class:`~vunet_gym.shields.floor_scores.FloorEstimator`; None loads
            ``FloorNet.from_pretrained()`` (estimator "floornet").
        gonet: a :class:`TraversabilityEstimator`; None loads ``GONet.from_pretrained()``
            (estimator "gonet").
        maps: estimator "floornet": "grid" or "frames" (see above, ``MAPS``).
    """

    lazy_paths = True

    def __init__(self, env: gym.Env, mode: str = "multipath",
                 vunet: FuturePredictor | None = None, gonet: TraversabilityEstimator | None = None,
                 floornet: FloorEstimator | None = None, estimator: str | None = None,
                 maps: str = "grid", **shield_kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, mode=mode, vunet=vunet, gonet=gonet,
                                                 floornet=floornet, estimator=estimator,
                                                 maps=maps, **shield_kwargs,
                                                 _disable_deepcopy=True)
        super().__init__(env, mode, **shield_kwargs)
        estimator = estimator or ("gonet" if gonet is not None else "floornet")
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
        if (gonet, floornet)[estimator == "gonet"] is not None:
            raise ValueError(f"estimator {estimator!r} does not use the "
                             f"{'floornet' if estimator == 'gonet' else 'gonet'} given")
        if maps not in MAPS:
            raise ValueError(f"maps must be one of {MAPS}, got {maps!r}")
        self.estimator, self.maps = estimator, maps
        self.vunet = _pretrained("VUNet") if vunet is None else vunet
        self.gonet = self.floornet = None
        if estimator == "gonet":
            self.gonet = _pretrained("GONet") if gonet is None else gonet
        else:
            self.floornet = _pretrained("FloorNet") if floornet is None else floornet
        scorer = self.gonet or self.floornet
        if self.vunet.image_size != scorer.image_size:
            raise ValueError(f"vunet takes {self.vunet.image_size} px frames but {estimator} "
                             f"{scorer.image_size} px: pass models of one image_size")
        self.image_size = self.vunet.image_size
        self.observation_hint = (f"Make the env with image_view='fisheye' and image_size="
                                 f"{self.image_size} (the models' image_size), or pass vunet= "
                                 f"and {estimator}= for these frames.")
        self._check_observations(env.observation_space)
        self.temporal = bool(getattr(self.gonet, "temporal", False))
        self._forget()
        self._check_predictor(f"vunet / {estimator}")
        self._forget()

    def _forget(self) -> None:
        """Drop what the shield remembers of the real frames (a new episode)."""
        # GONet-t: the state after the real frames fed so far, the real frames since (not fed:
        # applied without being scored), and (frame, state after it, p(t)) of the frame scored
        # last, reused while the same frame is assessed again
        self._lstm_state: Any = None
        self._unfed: list[np.ndarray] = []
        self._lstm: tuple[np.ndarray, Any, float] | None = None
        # GONet, FloorNet: (frame, its score: GONet's p or FloorNet's (S, S) map) of the last
        # two real frames scored, reused while the same frame is assessed again (the current
        # frame becomes the next one's t-1)
        self._real: list[tuple[np.ndarray, np.ndarray]] = []

    def observation_needs(self) -> dict[str, Entry]:
        """``image``, ``prev_image`` uint8 (S, S, 3) with S = ``image_size``; ``twist`` (2,)."""
        frame = Entry((self.image_size, self.image_size, 3), np.uint8)
        return {"image": frame, "prev_image": frame, "twist": Entry((2,), np.floating)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._forget()
        return super().reset(seed=seed, options=options)

    def apply(self, verdict: dict[str, Any]):
        if self.temporal and self._obs is not None:  # the current real frame becomes the past
            real = self._obs["image"]
            if self._lstm is not None and np.array_equal(self._lstm[0], real):
                self._lstm_state, self._unfed = self._lstm[1], []
            else:
                self._unfed.append(real.copy())
            self._lstm = None
        return super().apply(verdict)

    def _current_probabilities(self, obs: dict[str, np.ndarray],
                               twists: np.ndarray) -> np.ndarray:
        """p(t) (rows,) from the real frame alone: GONet's (or GONet-t's) p, the same for every
        row, or FloorNet's map over each row's next footprint."""
        cur = obs["image"]
        if self.temporal:
            return np.full(len(twists), self._temporal_now(cur)[1])
        score = self._real_score(cur)
        if self.floornet is None:
            return np.full(len(twists), score)
        maps = np.broadcast_to(score, (len(twists), 1, *score.shape))
        return footprint_scores(maps, swept_masks(twists[:, 0]))[:, 0]

    def _real_score(self, frame: np.ndarray) -> np.ndarray:
        """GONet's p () or FloorNet's map (S, S) float32 of the real ``frame``, each frame
        scored once (the last two are kept)."""
        for seen, score in self._real:
            if np.array_equal(seen, frame):
                return score
        score = np.asarray(self.floornet.floor(frame[None]) if self.floornet is not None
                           else self.gonet.traversability(frame[None]), np.float32)[0]
        if self.floornet is not None and score.shape != frame.shape[:2]:
            raise PredictionError(f"FloorNet returned a map of shape {score.shape}, expected "
                                  f"{frame.shape[:2]}")
        self._real = [*self._real[-1:], (frame.copy(), score)]
        return score

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        cur = obs["image"]
        now = self._current_probabilities(obs, twists)[:, None]
        if self.floornet is not None and self.maps == "grid":
            moved = np.asarray(self.vunet.move_maps(
                obs["prev_image"], cur, obs["twist"], twists.astype(np.float32),
                self._real_score(obs["prev_image"]), self._real_score(cur)))
            if moved.shape != (*twists.shape[:2], *cur.shape[:2]):
                raise PredictionError(f"VUNet moved maps to shape {moved.shape}, expected "
                                      f"{(*twists.shape[:2], *cur.shape[:2])}")
            return np.concatenate([now, map_probabilities(moved, twists)], axis=1)
        predicted = np.asarray(self.vunet.predict(obs["prev_image"], cur, obs["twist"],
                                                  twists.astype(np.float32)))
        expected = (*twists.shape[:2], *cur.shape)
        if predicted.shape != expected:
            raise PredictionError(f"VUNet returned shape {predicted.shape}, expected {expected}")
        if self.floornet is not None:
            try:
                future = floor_probabilities(self.floornet, predicted, twists)
            except ValueError as err:  # a map of the wrong shape: an unusable output
                raise PredictionError(str(err)) from err
        elif self.temporal:
            future, _ = self.gonet.sequences(predicted, self._temporal_now(cur)[0])
        else:
            frames = predicted.reshape(-1, *cur.shape)
            p = np.asarray(self.gonet.traversability(frames), np.float64)
            if p.shape != (len(frames),):
                raise PredictionError(f"GONet returned shape {p.shape}, expected "
                                      f"({len(frames)},)")
            future = p.reshape(twists.shape[:2])
        return np.concatenate([now, future], axis=1)

    def _temporal_now(self, cur: np.ndarray) -> tuple[Any, float]:
        """GONet-t as in the authors' node: the LSTM state carried over the real frames scores
        the current frame ``cur`` (once per real step, however often the same frame is
        assessed) -> (the state after it, from which each path's predictions continue, p(t))."""
        if self._lstm is None or not np.array_equal(self._lstm[0], cur):
            p_real, state = self.gonet.sequences(np.stack([*self._unfed, cur])[None],
                                                 self._lstm_state)
            self._lstm = (cur.copy(), state, float(p_real[0, -1]))
        return self._lstm[1], self._lstm[2]


def vunet_gonet_shield(env: gym.Env, mode: str = "multipath",
                       gonet: TraversabilityEstimator | None = None, **kwargs: Any) -> VUNetShield:
    """The paper's :class:`VUNetShield`: VUNet's views scored by GONet (by default the shipped
    one)."""
    return VUNetShield(env, mode, gonet=gonet, estimator="gonet", **kwargs)
