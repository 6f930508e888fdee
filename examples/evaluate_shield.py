"""A closed-loop evaluation: scripted drivers on held-out buildings, with and without a shield.

The same as ``vunet-gym eval-shield --scenarios Static --drivers careful,reckless
--shields none,floor --episodes 3 --out DIR``. Each cell (scenario x driver x shield) drives
the same seeded episodes; ``avoided`` is the share of the unshielded run's collisions and falls
that the shield prevents, ``false stops`` the share of steps on which it stopped or steered
although a privileged look-ahead in the simulator finds the driver's command safe. Results go
to ``DIR/results.md``, ``results.json`` and ``eval_shield.png``; a rerun resumes.

    python examples/evaluate_shield.py --out out/example_eval
    python examples/evaluate_shield.py --out /tmp/e --episodes 1 --max-steps 10
"""

from __future__ import annotations

import argparse

from vunet_gym.evaluation.closed_loop import EvalConfig, run_eval


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="out/example_eval")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per cell")
    parser.add_argument("--max-steps", type=int, default=150, help="periods of 1/3 s per episode")
    parser.add_argument("--mode", default="multipath", choices=("multipath", "early_warning"))
    args = parser.parse_args()

    cfg = EvalConfig(out=args.out, scenarios=("Static",), drivers=("careful", "reckless"),
                     shields=("none", "floor"), episodes=args.episodes,
                     max_steps=args.max_steps, mode=args.mode)
    result = run_eval(cfg)
    for r in result["results"]:
        avoided = "-" if r["avoided"] is None else f"{r['avoided']:.0%}"  # None: nothing to avoid
        print(f"{r['scenario']} {r['driver']:8s} {r['shield']:5s}: {r['episodes']} episodes, "
              f"{round(r['success_rate'] * r['episodes'])} goals, {r['violations']} collisions "
              f"or falls, avoided {avoided}, false stops {r['false_stop_rate']:.1%}")
    print(f"tables: {result['markdown']}, plot: {result['plot']}")


if __name__ == "__main__":
    main()
