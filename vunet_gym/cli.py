"""The ``vunet-gym`` command line: one entry point with subcommands."""

from __future__ import annotations

import argparse
import json
import sys


def _demo(args: argparse.Namespace) -> None:
    from vunet_gym.demo import run_demo

    summary = run_demo(args.out, steps=args.steps, seed=args.seed)
    print(f"demo: {summary['steps']} steps in {summary['episodes']} episode(s), "
          f"{summary['collisions']} collision(s), {summary['falls']} fall(s), "
          f"{summary['goals']} goal(s) reached")
    print(f"video:  {summary['video']}")
    print(f"frames: {summary['frames_png']}")
    print(f"views:  {summary['views_png']}")


DEFAULT_EPISODES = {"gs2": 120, "gs3": 80, "gs3-moving": 40, "ped": 40}


def _generate(args: argparse.Namespace) -> None:
    from vunet_gym.datagen import GenConfig, generate

    episodes = args.episodes or DEFAULT_EPISODES[args.kind]
    cfg = GenConfig(args.kind, args.out, episodes, args.steps, args.seed, args.buildings,
                    args.depth)
    s = generate(cfg, workers=args.workers)
    print(f"{args.kind}: {s['generated']} episode(s) generated, {s['skipped']} already there; "
          f"{s['frames_generated']} frames in {s['seconds']:.1f} s "
          f"({s['frames_per_s']:.1f} frames/s); {s['total_episodes']} episodes under {args.out}")


def _data_stats(args: argparse.Namespace) -> None:
    import os

    from vunet_gym.datastats import data_stats, format_stats

    montage = args.montage or os.path.join(args.dir, "montage.png")
    print(format_stats(data_stats(args.dir, montage=montage)))


def _bench(args: argparse.Namespace) -> None:
    if args.what == "shield":
        from vunet_gym.bench_shield import bench_shield, format_bench_shield

        result = bench_shield()
        print(json.dumps(result) if args.json else format_bench_shield(result))
    if args.what == "data":
        from vunet_gym.bench_data import bench_data

        result = bench_data(episodes=args.episodes)
        if args.json:
            print(json.dumps(result))
            return
        print(f"gs2 generation: {result['frames_per_s_1']:.1f} frames/s with 1 worker, "
              f"{result['frames_per_s_2']:.1f} frames/s with 2 workers (target >= 60)")
    if args.what == "world":
        from vunet_gym.bench_world import bench_world

        result = bench_world(frames=args.frames, people=args.people)
        if args.json:
            print(json.dumps(result))
            return
        print(f"fisheye frame       {result['fisheye_ms']:.1f} ms median (target <= 20)")
        print(f"naive fisheye frame {result['naive_fisheye_ms']:.1f} ms median "
              f"(speed-up x{result['speedup']:.1f}, target >= 3)")
        print(f"env.step rate       {result['steps_per_s']:.1f} steps/s with "
              f"{result['people']} people (target >= 25)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vunet-gym",
        description="Simulated camera-only safety for mobile robots (VUNet / GONet in pybullet). "
        "Units: metres, seconds, radians; twists are [v m/s, omega rad/s].")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="drive a scripted teleoperator among crossing people and "
                          "write a video and a PNG strip of camera frames")
    demo.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    demo.add_argument("--steps", type=int, default=90,
                      help="control periods of 1/3 s to drive (default: 90 = 30 s)")
    demo.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    demo.set_defaults(func=_demo)

    gen = sub.add_parser("generate", help="generate a synthetic GO-Stanford-style data set "
                         "(resumable: rerun the same command to finish it)")
    gen.add_argument("kind", choices=["gs2", "gs3", "gs3-moving", "ped"],
                     help="gs2: robot moving in static buildings; gs3: fixed robot watching "
                     "people; gs3-moving: robot moving among people; ped: people crossing")
    gen.add_argument("--out", required=True, help="data set folder (episodes go in OUT/KIND/)")
    gen.add_argument("--episodes", type=int, default=None,
                     help=f"episodes (default per kind: {DEFAULT_EPISODES})")
    gen.add_argument("--steps", type=int, default=100,
                     help="frames per episode at 1/3 s (default: 100); fewer if it ends early")
    gen.add_argument("--seed", type=int, default=0,
                     help="run seed: buildings, splits and episodes (default: 0)")
    gen.add_argument("--buildings", type=int, default=40,
                     help="building pool size, split 70/15/15 by building (default: 40)")
    gen.add_argument("--workers", type=int, default=2, help="processes (default: 2)")
    gen.add_argument("--depth", action="store_true", help="also store the Kinect-like depth")
    gen.set_defaults(func=_generate)

    stats = sub.add_parser("data-stats", help="counts per split and kind, label balance, twist "
                           "ranges, and a montage PNG of sample frames")
    stats.add_argument("dir", help="data set folder given to `generate --out`")
    stats.add_argument("--montage", default=None, help="PNG path (default: DIR/montage.png)")
    stats.set_defaults(func=_data_stats)

    bench = sub.add_parser("bench", help="benchmarks that print their figures")
    bench.add_argument("what", choices=["world", "data", "shield"],
                       help="world: camera frame time and step rate; data: generation rate; "
                       "shield: one shield decision's latency")
    bench.add_argument("--episodes", type=int, default=4,
                       help="data: gs2 episodes per worker count (default: 4)")
    bench.add_argument("--frames", type=int, default=60, help="frames to time (default: 60)")
    bench.add_argument("--people", type=int, default=5, help="walking people (default: 5)")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.set_defaults(func=_bench)

    from vunet_gym.cli_shield import add_shield_commands

    add_shield_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.func(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
