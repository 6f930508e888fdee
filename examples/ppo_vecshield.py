"""Stable-Baselines3 PPO on a vector env, with one batched safety shield over all sub-envs.

``VecShield`` wraps an SB3 ``VecEnv`` of plain (unshielded) vunet-gym envs: every step it
looks at each sub-env's camera frames and the policy's proposed command [v m/s, omega rad/s],
and replaces a command it predicts unsafe (slower, steered or stopped) before the sub-envs
step. For the default "floor" shield the network runs once per step for all sub-envs.

    python examples/ppo_vecshield.py                       # 4 envs, 2048 steps (a few minutes)
    python examples/ppo_vecshield.py --envs 2 --steps 32   # a smoke run (seconds)

What the policy sees here is the env's own observation (camera images, measured twist, goal);
``vunet-gym train-rl --shield floor --batched`` is the full pipeline, with a compact policy
observation, held-out evaluations, checkpoints and PPO-Lag as a baseline.
"""

from __future__ import annotations

import argparse
import os

from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import vunet_gym  # noqa: F401  (registers the vunet_gym/... env ids)
from vunet_gym.shields import VecShield


class ShieldCounts(BaseCallback):
    """Counts the shield's interventions and the collisions or falls ("cost") during training."""

    def __init__(self) -> None:
        super().__init__()
        self.steps = self.interventions = self.cost = 0

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            self.steps += 1
            self.interventions += bool(info["shield"]["intervened"])
            self.cost += info["cost"]
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, default=4, help="sub-envs (default: 4)")
    parser.add_argument("--steps", type=int, default=2048,
                        help="env steps in all, a multiple of --envs (default: 2048)")
    parser.add_argument("--mode", default="multipath", choices=("multipath", "early_warning"))
    parser.add_argument("--out", default="out/examples", help="where the model goes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    # plain sub-envs: 100-period (33 s) episodes of goal reaching in static buildings
    venv = make_vec_env("vunet_gym/Static-v0", n_envs=args.envs, seed=args.seed,
                        env_kwargs={"max_episode_steps": 100})
    venv = VecShield(venv, "floor", mode=args.mode)  # the default shield, batched

    n_steps = max(8, min(256, args.steps // args.envs))  # rollout length per sub-env
    model = PPO("MultiInputPolicy", venv, n_steps=n_steps, batch_size=n_steps,
                n_epochs=2, seed=args.seed, verbose=0)
    counts = ShieldCounts()
    model.learn(total_timesteps=args.steps, callback=counts)

    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "ppo_vecshield.zip")
    model.save(path)
    venv.close()
    print(f"ppo_vecshield: {counts.steps} env steps on {args.envs} envs, "
          f"{counts.interventions} shield interventions, {int(counts.cost)} collisions or falls; "
          f"model saved to {path}")


if __name__ == "__main__":
    main()
