"""``FloorShield``: the camera-only shield on one-shot future floor maps and the robot's geometry.

One FloorNet pass per decision (the two-frame variant, ``vunet-gym train floornet-future-wide``
in both modes, ``FLOOR_WEIGHTS``) maps
the floor that is drivable now and 1 .. H control periods from now, all in the current view's
pixels: the people's motion is learned, the robot's own motion is not an input. Each candidate
row (a twist held for H periods) is then pure geometry
(:func:`vunet_gym.models.footprint.path_masks`): p(t + k) is the lowest floor probability over
the floor the disc sweeps in period k + 1, placed where the current view sees it, on the maps of
k and k + 1 periods ahead (the period's start and end). So every row of every mode costs the same
single net call, obstacles beside a path do not count, and the look-ahead is the distance the
robot drives plus ``lookahead``, not a learned guess at the one-bit label's 0.6 m edge.

Slowing keeps the reach (multi-path, ``keep_reach``): a slowed proposal is scored with its
lookahead grown by the speed it sheds times one period, so its first period's footprint ends
where the proposal's does. Slowing then never takes the robot closer to what the proposal would
have met than the proposal itself may go: with each row's own reach a robot creeps up to a wall
at 1/2 and 1/4 speed until, 0.1-0.25 m away, the maps read the floor as free and it speeds up
into it (most of the reckless driver's collisions on the validation buildings). After
``hold_steps`` stops in a row the slowed rows go back to their own reach, so the creep rule
still ends a hold.

Steering keeps a margin (multi-path, ``steer_margin``): a path the shield would steer into (not
the proposal, nor a path the driver proposes itself) is scored on a disc ``steer_margin`` wider.
Without it the reckless driver's collisions are grazes: their contact points lie 5-18 mm inside
the disc's swept edge, at a wall's corner or a doorframe, which a 128 px map blurred over by a
pixel or two cannot resolve. The driver's own rows keep the disc, so a careful driver is not
stopped for passing close to a wall, and after ``hold_steps`` stops in a row the paths lose the
margin too, so a tight doorway the shield would only steer through does not become a hold.

Near-field memory (``memory_steps``): the maps are lowered to what the last periods' maps said
about the floor within ``memory_reach`` of the robot (:class:`~vunet_gym.shields.floor_memory.
FloorMemory`, moved by odometry), so an obstacle the net saw from further away still counts
when, close up, it fills the bottom of the lens and the net reads it as floor.

The env must give ``image`` and ``prev_image`` uint8 (S, S, 3) (the fisheye view at the net's
``image_size``) and ``twist`` (2,) float, as for :class:`~vunet_gym.shields.VUNetShield`.
"""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from vunet_gym.envs.constants import CONTROL_PERIOD
from vunet_gym.models.footprint import FOOTPRINT_MARGIN, LOOKAHEAD, path_masks
from vunet_gym.shields.base import Entry, PredictionError, Shield
from vunet_gym.shields.floor_memory import MEMORY_FADE, MEMORY_REACH, FloorMemory
from vunet_gym.shields.vunet_shield import _pretrained

FLOOR_WEIGHTS = {"multipath": "floornet-future-wide", "early_warning": "floornet-future-wide"}
"""The shipped FloorNet-future of each mode (weights file stems), chosen on the tuning pool
(60 buildings, 60 episodes per cell, both nets fine-tuned on varied looks). Early warning,
Static / Pedestrians / Crossing: width 24 stops the careful driver on 1.7 / 2.2 / 2.5 % of its
steps, for 2 s at most, against 6.9 / 9.2 / 6.6 % and 44 s at width 16, with reckless charges
avoided 98 / 95 / 93 % against 98 / 92 / 97 %; multi-path kept its width-24 net (0.7 / 1.3 /
1.0 %)."""
FLOOR_P_MIN = {"multipath": 0.8, "early_warning": 0.7}
"""The default threshold of each mode, chosen on the validation buildings and kept by the
calibration rule (:mod:`vunet_gym.evaluation.calibration`) on the tuning pool, 60 episodes per
scenario: multi-path 0.8 / 0.9 / 0.95 bound the reckless driver's miss rate at 15.2 / 13.2 /
10.4 % for careful false stops of 1.0 / 3.5 / 7.3 %, early warning 0.7 / 0.8 / 0.9 at 9.0 /
10.4 / 7.5 % for 2.2 / 2.4 / 5.3 %; none certifies 5 %, and within 3 % false stops 0.8 and 0.7
bound it lowest. First, on the validation buildings: multi-path, on the
operating curve (careful and reckless drivers, 6 episodes per scenario): 39 / 56 / 72 % of the
reckless collisions avoided at 13.7 / 17.6 / 31.3 % false stops for p_min 0.7 / 0.8 / 0.9.
Early warning (20 episodes per cell, three scenarios and drivers), 0.7 against 0.8: the same 5
of 60 reckless charges hit, careful false stops 25.0 against 26.3 %, noisy 15.4 against 18.9 %
(Crossing alone slightly worse). A footprint's score is its lowest pixel, and FloorNet's errors
are missed obstacles more than false ones, so the paper's 0.5 is too low here."""

FLOOR_P_CREEP: dict[str, float | None] = {"multipath": 0.5, "early_warning": 0.5}
"""The creep's threshold of each mode (``Shield``'s ``p_creep``; None = ``p_min``), chosen on the
validation buildings: the paper's 0.5. At the multi-path holds there, a doorway seam the label
calls floor, the creep's p(t) reads 0.57-0.62, under p_min 0.8. At 0.5, 20 episodes per cell,
Static / Pedestrians / Crossing: careful false stops 20.6 / 11.7 / 11.3 % against 31.4 / 16.5 /
20.3 % (multi-path) and 4.8 / 3.6 / 4.9 % against 14.6 / 3.7 / 5.1 % (early warning), the same
reckless charges hitting (9 and 1 of 60)."""

FLOOR_MEMORY: dict[str, tuple[int, float, float] | None] = {"multipath": (3, 0.6, 1.0),
                                                            "early_warning": None}
"""The near-field memory of each mode (module docstring), (periods, reach m, fade), or None
(none), chosen on the tuning pool (60 buildings, 60 episodes per cell). Multi-path: 3 periods
within 0.6 m, no fading, cut the reckless driver's misses 4 / 5 / 8 -> 2 / 4 / 2 of 60 (Static
/ Pedestrians / Crossing) for careful false stops of 2.4 / 2.7 / 2.4 % of its steps (0.7 /
1.3 / 1.0 % without), the fewest misses within 3 %; fading at 0.8 per period: 4 / 4 / 3 at 1.3
/ 1.8 / 1.4 %. Early warning keeps none: 3 periods within 0.6 m cut its reckless misses 8 -> 5
of 180 but stopped the careful driver on 3.2 / 4.4 / 4.4 % of its steps (against 1.7 / 2.2 /
2.5 %), fading at 0.8 per period on 2.8 / 3.3 % (Static / Pedestrians), and 2 periods within
0.5 m kept the same 8 misses."""

STEER_MARGIN = 0.05
"""Metres added to the disc's radius on the paths the shield steers into (multi-path, until a
hold; module docstring)."""


class FutureFloorEstimator(Protocol):
    """What the shield needs of a two-frame ``vunet_gym.FloorNet``."""

    image_size: int  # side S of the square frames it takes, px
    steps: int  # maps per call: now and steps - 1 periods ahead

    def future(self, prev: np.ndarray, cur: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """uint8 (S, S, 3) frames t-1, t and the measured twist (2,) -> (1, steps, S, S)
        floor probabilities in [0, 1], in the current view."""


def path_probabilities(maps: np.ndarray, twists: np.ndarray,
                       lookahead: float | np.ndarray = LOOKAHEAD,
                       margin: float | np.ndarray = FOOTPRINT_MARGIN) -> np.ndarray:
    """(R, H + 1) float32 traversable probabilities of rows ``twists`` (R, 2) held for H
    periods, from future floor ``maps`` (K, S, S), K >= H + 1 (module docstring); ``H`` is
    ``K - 1``; ``lookahead`` and ``margin`` (added to the disc's radius): metres, one for every
    row or (R,) one per row."""
    horizon = len(maps) - 1
    masks = path_masks(twists, horizon + 1, lookahead=lookahead, margin=margin)  # (R, H+1, S, S)
    ends = np.minimum(maps, np.concatenate([maps[1:], maps[-1:]]))  # period start and end
    out = np.ones(masks.shape[:2], np.float32)
    for r, k in zip(*np.nonzero(masks.any(axis=(2, 3))), strict=True):
        out[r, k] = ends[k][masks[r, k]].min()
    return out


def _matching(twists: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(R,) bool: row r of ``twists`` (R, 2) is one of ``others`` (K, 2), to 1e-6."""
    close = np.isclose(twists[:, None], others[None], rtol=0.0, atol=1e-6)
    return close.all(axis=2).any(axis=1)


class FloorShield(Shield):
    """The shield of the module docstring.

    Args:
        env, mode, and the keyword arguments of :class:`~vunet_gym.shields.base.Shield`.
        floornet: a :class:`FutureFloorEstimator`; None loads ``weights``.
        weights: a two-frame FloorNet's ``.safetensors`` file (e.g. one ``vunet-gym train
            floornet-future`` wrote) for ``floornet=None``; None: the shipped weights of
            ``mode`` (``FLOOR_WEIGHTS``).
        lookahead: metres of floor beyond each period's travel that must be free.
        p_min: the traversable-probability threshold; None: ``FLOOR_P_MIN`` of ``mode``.
        p_creep: the creep's threshold; None: ``FLOOR_P_CREEP`` of ``mode``, at most ``p_min``.
        keep_reach: multi-path: slowed proposals keep the proposal's reach (module docstring);
            False scores each row on its own travel plus ``lookahead``.
        steer_margin: multi-path: metres added to the disc's radius on the paths the shield
            steers into, until a hold (``STEER_MARGIN``; module docstring); 0 = the disc.
        memory_steps: periods the near-field memory keeps a map (module docstring); 0 = none;
            None: ``FLOOR_MEMORY`` of ``mode``.
        memory_reach: metres from the robot's centre the memory covers (None: the mode's, else
            ``floor_memory.MEMORY_REACH``).
        memory_fade: a remembered map's evidence (1 - p) is scaled by this per period of age
            (None: the mode's, else ``floor_memory.MEMORY_FADE``).
    """

    def __init__(self, env: gym.Env, mode: str = "multipath",
                 floornet: FutureFloorEstimator | None = None, weights: str | None = None,
                 lookahead: float = LOOKAHEAD,
                 p_min: float | None = None, p_creep: float | None = None,
                 keep_reach: bool = True, steer_margin: float = STEER_MARGIN,
                 memory_steps: int | None = None, memory_reach: float | None = None,
                 memory_fade: float | None = None, **shield_kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, mode=mode, floornet=floornet,
                                                 weights=weights, lookahead=lookahead,
                                                 p_min=p_min, p_creep=p_creep,
                                                 keep_reach=keep_reach,
                                                 steer_margin=steer_margin,
                                                 memory_steps=memory_steps,
                                                 memory_reach=memory_reach,
                                                 memory_fade=memory_fade, **shield_kwargs,
                                                 _disable_deepcopy=True)
        p_min = FLOOR_P_MIN.get(mode, FLOOR_P_MIN["multipath"]) if p_min is None else p_min
        if p_creep is None and FLOOR_P_CREEP.get(mode) is not None:
            p_creep = min(FLOOR_P_CREEP[mode], p_min)  # never over the shield's own threshold
        super().__init__(env, mode, p_min=p_min, p_creep=p_creep,
                         **shield_kwargs)  # (refuses an unknown mode)
        if not lookahead >= 0.0:
            raise ValueError(f"lookahead must be >= 0 m, got {lookahead}")
        if weights is not None and not str(weights).endswith(".safetensors"):
            raise ValueError(f"weights must be a .safetensors file, got {weights!r}")
        self.floornet = (_pretrained("FloorNet", str(weights or FLOOR_WEIGHTS[mode]))
                         if floornet is None else floornet)
        if self.floornet.steps < self.horizon + 1:
            raise ValueError(f"horizon {self.horizon} needs a FloorNet of >= {self.horizon + 1} "
                             f"maps; this one gives {self.floornet.steps}")
        if not steer_margin >= 0.0:
            raise ValueError(f"steer_margin must be >= 0 m, got {steer_margin}")
        self.lookahead, self.keep_reach, self.steer_margin = lookahead, keep_reach, steer_margin
        steps, reach, fade = FLOOR_MEMORY.get(mode) or (0, MEMORY_REACH, MEMORY_FADE)
        steps = steps if memory_steps is None else memory_steps
        if steps < 0:
            raise ValueError(f"memory_steps must be >= 0, got {steps}")
        self.memory = (FloorMemory(self.floornet.image_size, steps,
                                   reach if memory_reach is None else memory_reach,
                                   fade if memory_fade is None else memory_fade)
                       if steps else None)
        self._seen: np.ndarray | None = None  # the current view's map "now", once scored
        self._proposed = np.zeros(2)
        self.image_size = self.floornet.image_size
        self.observation_hint = (f"Make the env with image_view='fisheye' and image_size="
                                 f"{self.image_size} (FloorNet's image_size).")
        self._check_observations(env.observation_space)
        self._check_predictor("floornet")

    def observation_needs(self) -> dict[str, Entry]:
        """``image``, ``prev_image`` uint8 (S, S, 3) with S = ``image_size``; ``twist`` (2,)."""
        frame = Entry((self.image_size, self.image_size, 3), np.uint8)
        return {"image": frame, "prev_image": frame, "twist": Entry((2,), np.floating)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self.memory is not None:
            self.memory.clear()
        self._seen = None
        return super().reset(seed=seed, options=options)

    def apply(self, verdict: dict[str, Any]):
        """``Shield.apply``, then :meth:`remember` the new observation's twist."""
        out = super().apply(verdict)
        self.remember(out[0]["twist"])
        return out

    def remember(self, twist: np.ndarray) -> None:
        """Let the near-field memory keep the view last scored and move on by ``twist`` (2,),
        the odometry's twist to the next view (``apply`` does it after every step; call it
        yourself when you score a drive's frames with ``assess(action, obs)`` alone)."""
        if self.memory is not None:
            self.memory.remember(self._seen, twist)
        self._seen = None

    def candidates(self, proposed: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
        """The base class's rows; remembers ``proposed`` for the slowed rows' reach."""
        self._proposed = np.asarray(proposed, np.float64)
        return super().candidates(proposed)

    def lookaheads(self, twists: np.ndarray) -> np.ndarray:
        """(R,) metres beyond each period's travel for rows ``twists`` (R, 2) of the last
        ``candidates`` call: ``lookahead``, grown by (1 - f) v dt for a row that is the proposal
        slowed by f (``keep_reach``, multi-path, until a hold; module docstring)."""
        out = np.full(len(twists), self.lookahead)
        if self.mode != "multipath" or not self.keep_reach or self._held():
            return out
        for f in self.slow_factors:
            out[_matching(twists, f * self._proposed[None])] += (
                (1.0 - f) * max(self._proposed[0], 0.0) * CONTROL_PERIOD)
        return out

    def margins(self, twists: np.ndarray) -> np.ndarray:
        """(R,) metres added to the disc's radius for rows ``twists`` (R, 2) of the last
        ``candidates`` call: ``FOOTPRINT_MARGIN``, grown by ``steer_margin`` for a multi-path
        path that is not the proposal (until a hold; module docstring)."""
        out = np.full(len(twists), FOOTPRINT_MARGIN)
        if self.mode != "multipath" or self._held():
            return out
        steer = _matching(twists, self.path_twists) & ~_matching(twists, self._proposed[None])
        out[steer] += self.steer_margin
        return out

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        if not np.array_equal(twists, np.broadcast_to(twists[:, :1], twists.shape)):
            raise ValueError("FloorShield scores rows that hold one twist for the horizon")
        maps = np.asarray(self.floornet.future(obs["prev_image"], obs["image"], obs["twist"]))
        expected = (1, self.floornet.steps, self.image_size, self.image_size)
        if maps.shape != expected:
            raise PredictionError(f"FloorNet returned shape {maps.shape}, expected {expected}")
        maps = maps[0, :self.horizon + 1]
        if self.memory is not None:
            self._seen = maps[0]
            maps = np.minimum(maps, self.memory.recall()[None])
        return path_probabilities(maps, twists[:, 0],
                                  self.lookaheads(twists[:, 0]), self.margins(twists[:, 0]))
