"""Traversable probabilities of candidate paths from dense floor maps: the default scoring of
:class:`~vunet_gym.shields.vunet_shield.VUNetShield`.

For row r (a twist sequence) and column k = 0 .. H: FloorNet's map of the view at t + k (k = 0:
the real current frame; k >= 1: VUNet's predicted frame after k periods of the row's twists) is
scored on the floor the robot's disc sweeps during the next period from that view's pose, along
the row's next twist (the last one for k = H): :func:`vunet_gym.models.footprint.swept_masks`
and :func:`~vunet_gym.models.footprint.footprint_scores`. Each view is asked only about the
floor the robot is about to cover from there, so obstacles beside the path do not count and the
look-ahead is the period's travel plus ``LOOKAHEAD``, not a guess at a 0.6 m edge.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from vunet_gym.models.footprint import footprint_scores, swept_masks


class FloorEstimator(Protocol):
    """What the shield needs of ``vunet_gym.FloorNet``."""

    def floor(self, images: np.ndarray) -> np.ndarray:
        """uint8 (N, S, S, 3) -> (N, S, S) drivable-floor probabilities in [0, 1]."""


def step_twists(twists: np.ndarray) -> np.ndarray:
    """(R, H + 1, 2): the twist driven during the period after each view k = 0 .. H of rows
    ``twists`` (R, H, 2) (the last twist again after view H)."""
    return np.concatenate([twists, twists[:, -1:]], axis=1)


def floor_probabilities(floornet: FloorEstimator, current: np.ndarray, predicted: np.ndarray,
                        twists: np.ndarray) -> np.ndarray:
    """(R, H + 1) float32 traversable probabilities (module docstring) from the current frame
    (S, S, 3) uint8, VUNet's predictions (R, H, S, S, 3) uint8 along ``twists`` (R, H, 2)."""
    rows, horizon = twists.shape[:2]
    frames = np.concatenate([current[None], predicted.reshape(-1, *current.shape)])
    maps = np.asarray(floornet.floor(frames), np.float32)
    if maps.shape != (len(frames), *current.shape[:2]):
        raise ValueError(f"FloorNet returned shape {maps.shape}, expected "
                         f"{(len(frames), *current.shape[:2])}")
    per_view = np.concatenate([np.broadcast_to(maps[:1], (rows, 1, *maps.shape[1:])),
                               maps[1:].reshape(rows, horizon, *maps.shape[1:])], axis=1)
    masks = swept_masks(step_twists(twists).reshape(-1, 2))  # (R * (H + 1), S, S)
    scores = footprint_scores(per_view.reshape(-1, 1, *maps.shape[1:]), masks)
    return scores.reshape(rows, horizon + 1)
