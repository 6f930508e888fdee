"""Your own shield: subclass ``Shield`` and say how a candidate command scores; the rules,
``info["shield"]``, the fail safe and the modes come with the base class.

``StaticFloorShield`` scores the candidates on one floor map of the current frame (the shipped
one-frame FloorNet) as if nothing in the scene moved: each candidate command, held for the
horizon, is scored period by period by the lowest floor probability under the floor the robot
would sweep. The shipped ``FloorShield`` does the same on maps that also predict where people
will be; swap in your own estimator where ``self.floornet`` is called. The same class then runs
over a Stable-Baselines3 vector env under ``VecShield``.

    python examples/custom_shield.py --steps 40
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

import vunet_gym  # noqa: F401  (registers the vunet_gym/... env ids)
from vunet_gym import FloorNet
from vunet_gym.shields import VecShield
from vunet_gym.shields.base import Entry, Shield
from vunet_gym.shields.floor_shield import path_probabilities


class StaticFloorShield(Shield):
    """A shield on one floor map of the current frame, the world taken as static.

    Args:
        env: a vunet_gym env (fisheye ``image`` uint8 (128, 128, 3)).
        mode: "multipath" or "early_warning".
        p_min: traversable-probability threshold a candidate must keep.
        **kwargs: the other keyword arguments of ``Shield``.
    """

    def __init__(self, env: gym.Env, mode: str = "multipath", p_min: float = 0.8,
                 **kwargs) -> None:
        super().__init__(env, mode, p_min=p_min, **kwargs)
        self.floornet = FloorNet.from_pretrained()  # shipped weights, no network access
        self._check_observations(env.observation_space)  # refuse an env without the image
        self._check_predictor("floornet")  # score once on a blank frame: fail here, not as stops

    def observation_needs(self) -> dict[str, Entry]:
        """The observation entries ``_probabilities`` reads."""
        return {"image": Entry((128, 128, 3), np.uint8)}

    def _probabilities(self, obs: dict[str, np.ndarray], twists: np.ndarray) -> np.ndarray:
        """Traversable probabilities (rows, horizon + 1) of the candidates ``twists``
        (rows, horizon, 2) [v m/s, omega rad/s]: column k is period k + 1 of each row."""
        floor = self.floornet.floor(obs["image"])[0]  # (128, 128) drivable-floor probabilities
        maps = np.repeat(floor[None], self.horizon + 1, axis=0)  # static: one map every period
        return path_probabilities(maps, twists[:, 0])  # each row holds one command


def drive(env: gym.Env, steps: int, seed: int) -> str:
    """Full speed straight ahead for at most ``steps`` periods; what happened."""
    env.reset(seed=seed)
    driven = changed = 0
    while driven < steps:
        _, _, terminated, truncated, info = env.step(np.array([0.5, 0.0], np.float32))
        driven += 1
        changed += bool(info.get("shield", {}).get("intervened"))
        if terminated or truncated:
            break
    hit = "a collision" if info["collision"] else "a fall" if info["fall"] else "no collision"
    return f"{driven} periods driven, {changed} commands changed, {hit}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=60, help="control periods of 1/3 s")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    plain = gym.make("vunet_gym/Static-v0")
    print(f"no shield: {drive(plain, args.steps, args.seed)}")
    shielded = StaticFloorShield(gym.make("vunet_gym/Static-v0"))
    print(f"StaticFloorShield: {drive(shielded, args.steps, args.seed)}")
    plain.close()
    shielded.close()

    # the same class over a vector env: one decider per sub-env, each sub-env a plain env
    venv = VecShield(DummyVecEnv([lambda: gym.make("vunet_gym/Static-v0")] * 2),
                     StaticFloorShield)
    venv.seed(args.seed)
    venv.reset()
    changed = hits = 0
    for _ in range(args.steps):
        _, _, _, infos = venv.step(np.tile(np.float32([0.5, 0.0]), (2, 1)))
        changed += sum(bool(i["shield"]["intervened"]) for i in infos)
        hits += sum(bool(i["collision"] or i["fall"]) for i in infos)
    venv.close()
    print(f"VecShield(StaticFloorShield), 2 envs: {2 * args.steps} steps, {changed} commands "
          f"changed, {hits} collisions or falls")


if __name__ == "__main__":
    main()
