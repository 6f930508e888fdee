"""Your own driving policy in a teleop-style loop, with the floor shield between it and the robot.

The policy here heads for the goal at full speed and ignores everything in its way, as a
careless teleoperator would; the shield keeps, slows, steers or stops each of its commands.
Replace ``my_policy`` with yours: it gets the observation and returns [v m/s, omega rad/s].

    python examples/teleop_policy.py                      # 150 periods (50 s) in Crossing-v0
    python examples/teleop_policy.py --mode early_warning --steps 20
"""

from __future__ import annotations

import argparse
from collections import Counter

import gymnasium as gym
import numpy as np

import vunet_gym  # noqa: F401  (registers the vunet_gym/... env ids)
from vunet_gym.shields import make_shield


def my_policy(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Full speed towards the goal: obs["goal"] is (distance m, bearing rad, left > 0)."""
    _, bearing = obs["goal"]
    return np.array([0.5, np.clip(2.0 * bearing, -1.0, 1.0)], np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="vunet_gym/Crossing-v0")
    parser.add_argument("--mode", default="multipath", choices=("multipath", "early_warning"))
    parser.add_argument("--steps", type=int, default=150, help="control periods of 1/3 s")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = make_shield("floor", gym.make(args.env), mode=args.mode)
    obs, info = env.reset(seed=args.seed)
    sources: Counter[str] = Counter()  # what the shield executed: "proposed", "stop", ...
    alarms = collisions = goals = episodes = shown = 0
    for t in range(args.steps):
        obs, reward, terminated, truncated, info = env.step(my_policy(obs))
        s = info["shield"]
        sources[s["source"]] += 1
        alarms += bool(s["alarm"])
        if s["intervened"] and shown < 5:  # the first interventions, as a teleop display would
            shown += 1
            print(f"t = {t / 3:4.1f} s: proposed {s['proposed'].round(2)}, executed "
                  f"{s['executed'].round(2)} ({s['source']})")
        collisions += bool(info["collision"] or info["fall"])
        goals += bool(info["success"])
        if terminated or truncated:
            episodes += 1
            obs, info = env.reset()
    env.close()
    kept = sources.pop("proposed", 0)
    print(f"teleop_policy: {args.steps} steps in {args.env} ({args.mode}), {kept} commands kept, "
          f"{sum(sources.values())} changed ({dict(sources)}), {alarms} alarms, "
          f"{collisions} collisions or falls, {goals} goals, {episodes} episodes ended")


if __name__ == "__main__":
    main()
