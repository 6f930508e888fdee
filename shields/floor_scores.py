"""Traversable probabilities of candidate paths from dense floor maps: the default scoring of
:class:`~vunet_gym.shields.vunet_shield.VUNetShield`'s predicted views.

For row r (a twist sequence) and column k = 1 .. H: the floor map of the view after k periods
of the row's twists (FloorNet's map of VUNet's predicted frame, or the real frames' maps moved
along VUNet's grids) is scored on the floor the robot's disc sweeps during the
next period from that view's pose, along the row's next twist (the last one for k = H):
:func:`vunet_gym.models.footprint.swept_masks` and
:func:`~vunet_gym.models.footprint.footprint_scores`. Each view is asked only about the floor
the robot is about to cover from there, so obstacles beside the path do not count and the
look-ahead is the period's travel plus ``LOOKAHEAD``, not a guess at a 0.6 m edge. The real
frame's column p(t) is the shield's own (scored once per frame, ``VUNetShield``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from vunet_gym.models.footprint import footprint_scores, swept_masks


class FloorEstimator(Protocol):
    """What the shield needs of ``vunet_gym.FloorNet``."""

    def floor(self, images: np.ndarray) -> np.ndarray:
        """uint8 (N, S, S, 3) -> (N, S, S) drivable-floor probabilities in [0, 1]."""


def next_twists(twists: np.ndarray) -> np.ndarray:
    """(R, H, 2): the twist driven during the period after each predicted view k = 1 .. H of
    rows ``twists`` (R, H, 2) (the last twist again after view H)."""
    return np.concatenate([twists[:, 1:], twists[:, -1:]], axis=1)


def floor_probabilities(floornet: FloorEstimator, predicted: np.ndarray,
                        twists: np.ndarray) -> np.ndarray:
    """(R, H) float32 traversable probabilities p(t + 1) .. p(t + H) (module docstring) of
    VUNet's predictions (R, H, S, S, 3) uint8 along ``twists`` (R, H, 2)."""
    frames = predicted.reshape(-1, *predicted.shape[2:])
    maps = np.asarray(floornet.floor(frames), np.float32)
    if maps.shape != frames.shape[:3]:
        raise ValueError(f"FloorNet returned shape {maps.shape}, expected {frames.shape[:3]}")
    return map_probabilities(maps.reshape(*twists.shape[:2], *maps.shape[1:]), twists)


def map_probabilities(maps: np.ndarray, twists: np.ndarray) -> np.ndarray:
    """(R, H) float32 traversable probabilities p(t + 1) .. p(t + H) (module docstring) of the
    floor ``maps`` (R, H, S, S) of the views after each period of ``twists`` (R, H, 2)."""
    if maps.shape[:2] != twists.shape[:2] or maps.ndim != 4:
        raise ValueError(f"maps of shape {maps.shape} for twists {twists.shape}: expected "
                         f"({twists.shape[0]}, {twists.shape[1]}, S, S)")
    masks = swept_masks(next_twists(twists).reshape(-1, 2))  # (R * H, S, S)
    flat = np.asarray(maps, np.float32).reshape(-1, 1, *maps.shape[2:])
    return footprint_scores(flat, masks).reshape(twists.shape[:2])
