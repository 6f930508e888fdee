"""``OracleShield``: a perfect predictor of what VUNet + GONet estimate (an upper bound).

It looks ahead in the simulation itself (``WorldEnv.simulate``: privileged, no rendering, the exact
state, people and random stream restored afterwards) and scores each step with the ground truth
that GONet is trained to predict: p(t + k) = 1.0 if the view after k periods is traversable and
nothing collided or fell on the way, else 0.0; p(t) is the current view's ground truth. The same
decision rules as the learned shield then apply, so the gap between the two is prediction error.
"""

from __future__ import annotations

import numpy as np
from vunet_gym.shields.base import Shield


def lookahead_scores(world, twists: np.ndarray) -> np.ndarray:
    """Ground-truth scores (rows, H + 1) of the twist sequences ``twists`` (rows, H, 2) from the
    current state of ``world`` (a :class:`~vunet_gym.envs.world_env.WorldEnv`)."""
    rows, horizon = twists.shape[:2]
    p = np.zeros((rows, horizon + 1))
    p[:, 0] = float(world.traversable())
    for i, seq in enumerate(twists):
        for k, step in enumerate(world.simulate(seq), start=1):
            if step["collision"] or step["fall"]:
                break
            p[i, k] = float(step["traversable"])
    return p


def proposal_collides(world, action: np.ndarray, horizon: int) -> bool:
    """True if holding ``action`` (2,) for ``horizon`` periods collides or falls (privileged)."""
    return any(s["collision"] or s["fall"] for s in world.simulate(np.tile(action, (horizon, 1))))


class OracleShield(Shield):
    """The shield with ground-truth look-ahead scores (see module docstring); same arguments as
    :class:`~vunet_gym.shields.base.Shield`. Multi-path scores the paths only when the proposed
    action is unsafe (each look-ahead costs about as much as a real step)."""

    lazy_paths = True

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        return lookahead_scores(self.env.unwrapped, twists)
