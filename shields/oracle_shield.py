"""``OracleShield``: a perfect predictor of what VUNet + GONet estimate (an upper bound).

It looks ahead in the simulation itself (``WorldEnv.simulate``: privileged, no rendering, in a
twin of the world set to its exact state, people and random stream; the world itself is not
touched) and scores each step with the ground truth that GONet is trained to predict:
p(t + k) = 1.0 if the view after k periods is traversable and nothing collided or fell on the
way, else 0.0; p(t) is the current view's ground truth. The same decision rules as the learned
shield then apply, so the gap between the two is prediction error.
"""

from __future__ import annotations

import numpy as np

from vunet_gym.shields import decision as dc
from vunet_gym.shields.base import Shield


def _score_steps(traversable_now: bool, steps: list[dict], horizon: int) -> np.ndarray:
    """(horizon + 1,) ground-truth scores of one simulated row: p(t) = ``traversable_now``,
    p(t + k) = the k-th step's view traversable with no collision or fall up to it."""
    p = np.zeros(horizon + 1)
    p[0] = float(traversable_now)
    for k, step in enumerate(steps, start=1):
        if step["collision"] or step["fall"]:
            break
        p[k] = float(step["traversable"])
    return p


def lookahead_scores(world, twists: np.ndarray) -> np.ndarray:
    """Ground-truth scores (rows, H + 1) of the twist sequences ``twists`` (rows, H, 2) from the
    current state of ``world`` (a :class:`~vunet_gym.envs.world_env.WorldEnv`)."""
    now = world.traversable()
    return np.stack([_score_steps(now, world.simulate(seq), twists.shape[1]) for seq in twists])


def judge_proposal(world, action: np.ndarray, horizon: int, p_min: float,
                   stop_steps: int) -> tuple[bool, bool]:
    """Privileged verdict on holding ``action`` (2,) for ``horizon`` periods: (it collides or
    falls, the oracle shield finds it safe: none of its ground-truth p(t) .. p(t + stop_steps)
    is below ``p_min``)."""
    steps = world.simulate(np.tile(action, (horizon, 1)))
    p = _score_steps(world.traversable(), steps, horizon)
    collides = any(s["collision"] or s["fall"] for s in steps)
    return collides, not bool(dc.unsafe(p[None], p_min, stop_steps)[0])


class OracleShield(Shield):
    """The shield with ground-truth look-ahead scores (see module docstring); same arguments as
    :class:`~vunet_gym.shields.base.Shield`. Multi-path scores the paths only when the proposed
    action is unsafe (each look-ahead costs about as much as a real step)."""

    lazy_paths = True

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        return lookahead_scores(self.env.unwrapped, twists)
