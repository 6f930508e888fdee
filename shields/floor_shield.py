"""``FloorShield``: the camera-only shield on one-shot future floor maps and the robot's geometry.

One FloorNet pass per decision (the two-frame variant, ``vunet-gym train floornet-future``) maps
the floor that is drivable now and 1 .. H control periods from now, all in the current view's
pixels: the people's motion is learned, the robot's own motion is not an input. Each candidate
row (a twist held for H periods) is then pure geometry
(:func:`vunet_gym.models.footprint.path_masks`): p(t + k) is the lowest floor probability over
the floor the disc sweeps in period k + 1, placed where the current view sees it, on the maps of
k and k + 1 periods ahead (the period's start and end). So every row of every mode costs the same
single net call, obstacles beside a path do not count, and the look-ahead is the distance the
robot drives plus ``lookahead``, not a learned guess at the one-bit label's 0.6 m edge.

Floor memory (``memory_decay``): what the maps missed close up, they often saw from further
away. The shield keeps the last view's map (fused as below), moves it into the current view by
the odometry driven since (``twist``, a static flat floor:
:func:`~vunet_gym.models.footprint.warp_floor_map`), relaxes it toward free by ``memory_decay``
per period, keeps the lower of it and the current map, and within ``memory_range`` metres of the
robot's centre, where the net's misses are, scores every map of this step on the lower of it and
the map. A wall read blocked at 0.5 m so stays blocked when, 0.2 m from it,
the net reads it as floor; the decay (> 0) forgets a person who walked away, and a robot
standing still before an unchanged view forgets in 1 / ``memory_decay`` periods, so memory
makes no fixed point. Fused only on the shield's own last observation (``assess`` without
``obs``), reset with the env.

The env must give ``image`` and ``prev_image`` uint8 (S, S, 3) (the fisheye view at the net's
``image_size``) and ``twist`` (2,) float, as for :class:`~vunet_gym.shields.VUNetShield`.
"""

from __future__ import annotations

import functools
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from vunet_gym.envs.constants import CONTROL_PERIOD
from vunet_gym.models.footprint import (
    LOOKAHEAD,
    floor_points,
    path_masks,
    pose_after_twists,
    warp_floor_map,
)
from vunet_gym.shields.base import Entry, PredictionError, Shield
from vunet_gym.shields.vunet_shield import _pretrained

WEIGHTS = "floornet-future"  # the shipped weights' file stem
FLOOR_P_MIN = 0.8
"""The default threshold, chosen on the validation buildings' operating curve (careful and
reckless drivers, 6 episodes per scenario; docs/experiments.md, session 14): avoided 39 / 56 /
72 % of the reckless collisions at 13.7 / 17.6 / 31.3 % false stops for p_min 0.7 / 0.8 / 0.9.
A footprint's score is its lowest pixel, and FloorNet's errors are missed obstacles more than
false ones, so the paper's 0.5 is too low here."""
MEMORY_RANGE = 0.5  # metres from the robot's centre within which the floor memory counts


def recall(memory: np.ndarray, moved: np.ndarray, decay: float) -> np.ndarray:
    """The remembered floor (S, S) float32 in the current view: ``memory`` (S, S), the last
    view's fused map, seen from ``moved`` [x, y, yaw] (the current pose in the last view's robot
    frame), plus ``decay``, capped at 1; 1 (no evidence) where the last view did not see the
    floor point."""
    moved_map = warp_floor_map(memory, np.asarray(moved, np.float64)[None], memory.shape[-1],
                               unseen=1.0)[0]
    return np.minimum(moved_map + decay, 1.0).astype(np.float32)


@functools.lru_cache(maxsize=4)
def near_floor(size: int, reach: float) -> np.ndarray:
    """(S, S) bool: lens pixels seeing the floor within ``reach`` metres of the robot's centre."""
    points, down = floor_points(size)
    return down & (np.hypot(points[..., 0], points[..., 1]) <= reach)


class FutureFloorEstimator(Protocol):
    """What the shield needs of a two-frame ``vunet_gym.FloorNet``."""

    image_size: int  # side S of the square frames it takes, px
    steps: int  # maps per call: now and steps - 1 periods ahead

    def future(self, prev: np.ndarray, cur: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """uint8 (S, S, 3) frames t-1, t and the measured twist (2,) -> (1, steps, S, S)
        floor probabilities in [0, 1], in the current view."""


def path_probabilities(maps: np.ndarray, twists: np.ndarray,
                       lookahead: float | np.ndarray = LOOKAHEAD) -> np.ndarray:
    """(R, H + 1) float32 traversable probabilities of rows ``twists`` (R, 2) held for H
    periods, from future floor ``maps`` (K, S, S), K >= H + 1 (module docstring); ``H`` is
    ``K - 1``; ``lookahead`` metres, one or (R,) one per row."""
    horizon = len(maps) - 1
    masks = path_masks(twists, horizon + 1, lookahead=lookahead)  # (R, H + 1, S, S)
    ends = np.minimum(maps, np.concatenate([maps[1:], maps[-1:]]))  # period start and end
    out = np.ones(masks.shape[:2], np.float32)
    for r, k in zip(*np.nonzero(masks.any(axis=(2, 3))), strict=True):
        out[r, k] = ends[k][masks[r, k]].min()
    return out


class FloorShield(Shield):
    """The shield of the module docstring.

    Args:
        env, mode, and the keyword arguments of :class:`~vunet_gym.shields.base.Shield`.
        floornet: a :class:`FutureFloorEstimator`; None loads the shipped
            ``floornet-future`` weights.
        lookahead: metres of floor beyond each period's travel that must be free.
        p_min: the traversable-probability threshold (``FLOOR_P_MIN``).
        memory_decay: floor memory (module docstring): how far toward free (probability per
            control period, > 0) a remembered map relaxes; None = no memory.
        memory_range: metres from the robot's centre within which the memory counts.
        min_reach: metres of arc the first period's footprint reaches at least (travel +
            lookahead, longer for slow rows): a slowed or slow row may not drive the robot
            into less floor than this seen free, where the maps miss close obstacles; 0 = none.
    """

    def __init__(self, env: gym.Env, mode: str = "multipath",
                 floornet: FutureFloorEstimator | None = None, lookahead: float = LOOKAHEAD,
                 p_min: float = FLOOR_P_MIN, memory_decay: float | None = None,
                 memory_range: float = MEMORY_RANGE, min_reach: float = 0.0,
                 **shield_kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, mode=mode, floornet=floornet,
                                                 lookahead=lookahead, p_min=p_min,
                                                 memory_decay=memory_decay,
                                                 memory_range=memory_range,
                                                 min_reach=min_reach,
                                                 **shield_kwargs, _disable_deepcopy=True)
        super().__init__(env, mode, p_min=p_min, **shield_kwargs)
        if not lookahead >= 0.0:
            raise ValueError(f"lookahead must be >= 0 m, got {lookahead}")
        if memory_decay is not None and not 0.0 < memory_decay <= 1.0:
            raise ValueError(f"memory_decay must be in (0, 1] per period or None, got "
                             f"{memory_decay}")
        if not memory_range > 0.0:
            raise ValueError(f"memory_range must be > 0 m, got {memory_range}")
        if not min_reach >= 0.0:
            raise ValueError(f"min_reach must be >= 0 m, got {min_reach}")
        self.memory_decay, self.memory_range, self.min_reach = memory_decay, memory_range, min_reach
        self._memory: np.ndarray | None = None  # the fused map of the frame ``_fused`` numbers
        self._recalled: np.ndarray | None = None  # the near recall fused into every map of it
        self._frame, self._fused = 0, -1  # observations since reset; the last one fused
        self._driven: list[np.ndarray] = []  # odometry twists since the fused frame
        self.floornet = _pretrained("FloorNet", WEIGHTS) if floornet is None else floornet
        if self.floornet.steps < self.horizon + 1:
            raise ValueError(f"horizon {self.horizon} needs a FloorNet of >= {self.horizon + 1} "
                             f"maps; this one gives {self.floornet.steps}")
        self.lookahead = lookahead
        self.image_size = self.floornet.image_size
        self.observation_hint = (f"Make the env with image_view='fisheye' and image_size="
                                 f"{self.image_size} (FloorNet's image_size).")
        self._check_observations(env.observation_space)

    def observation_needs(self) -> dict[str, Entry]:
        """``image``, ``prev_image`` uint8 (S, S, 3) with S = ``image_size``; ``twist`` (2,)."""
        frame = Entry((self.image_size, self.image_size, 3), np.uint8)
        return {"image": frame, "prev_image": frame, "twist": Entry((2,), np.floating)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._memory, self._recalled, self._frame, self._fused, self._driven = None, None, 0, -1, []
        return super().reset(seed=seed, options=options)

    def apply(self, verdict: dict[str, Any]):
        result = super().apply(verdict)
        self._frame += 1
        self._driven.append(np.asarray(result[0]["twist"], np.float64))
        return result

    def _remember(self, maps: np.ndarray) -> np.ndarray:
        """``maps`` (K, S, S) of the current frame fused with the floor memory (module
        docstring); the memory moves on to this frame the first time it is scored."""
        if self._fused != self._frame:
            now = maps[0]
            self._recalled = None
            if self._memory is not None:
                remembered = recall(self._memory, pose_after_twists(np.array(self._driven)),
                                    self.memory_decay)
                now = np.minimum(now, remembered)  # kept everywhere, used close up only
                self._recalled = np.where(near_floor(now.shape[-1], self.memory_range),
                                          remembered, 1.0).astype(np.float32)
            self._memory, self._fused, self._driven = now, self._frame, []
        return maps if self._recalled is None else np.minimum(maps, self._recalled[None])

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        if not np.array_equal(twists, np.broadcast_to(twists[:, :1], twists.shape)):
            raise ValueError("FloorShield scores rows that hold one twist for the horizon")
        maps = np.asarray(self.floornet.future(obs["prev_image"], obs["image"], obs["twist"]))
        expected = (1, self.floornet.steps, self.image_size, self.image_size)
        if maps.shape != expected:
            raise PredictionError(f"FloorNet returned shape {maps.shape}, expected {expected}")
        maps = maps[0, :self.horizon + 1]
        if self.memory_decay is not None and obs is self._obs and np.isfinite(maps).all():
            maps = self._remember(maps)
        held = twists[:, 0]
        lookahead = np.maximum(self.lookahead, self.min_reach - np.maximum(held[:, 0], 0.0)
                               * CONTROL_PERIOD)
        return path_probabilities(maps, held, lookahead)
