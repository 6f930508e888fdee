"""The ``vunet-gym`` command line: one entry point with subcommands."""

from __future__ import annotations

import argparse
import json
import sys


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--ray-address`` (:mod:`vunet_gym.backends`)."""
    parser.add_argument("--backend", choices=["local", "ray"], default="local",
                        help="where jobs run: local processes, or Ray tasks (needs pip install "
                        '-e ".[distributed]"; on a cluster OUT must be a path every node can '
                        "reach) (default: local)")
    parser.add_argument("--ray-address", default=None,
                        help="Ray cluster to join (auto, or HOST:6379 of its head node); "
                        "default: start a local Ray for this run")


def _demo(args: argparse.Namespace) -> None:
    from vunet_gym.apps.demo import DEMO_BUILDING, DEMO_SEED, DEMO_SHIELD, run_demo

    s = run_demo(args.out, steps=args.steps, driver=args.driver,
                 shield_name=args.shield or DEMO_SHIELD,
                 threads=args.threads, seed=DEMO_SEED if args.seed is None else args.seed,
                 building=DEMO_BUILDING if args.building is None else args.building)
    end = {"goal": "at the goal", "collision": "in a collision", "fall": "in a fall",
           "steps": "at the step limit"}[s["end"]]
    print(f"demo: a {s['driver']} teleoperator under the multi-path {s['shield']} shield in "
          f"building {s['building']} (seed {s['seed']}), {s['steps']} periods "
          f"({s['seconds']:.1f} s), ended {end}: {s['steers']} steer(s) + {s['slows']} slow(s) + "
          f"{s['stops']} stop(s) = {s['interventions']} intervention(s), {s['alarms']} alarm(s), "
          f"{s['collisions']} collision(s), {s['falls']} fall(s), {s['goals']} goal(s) reached, "
          f"{s['distance_m']:.1f} m driven")
    print(f"video: {s['video']}")
    print(f"gif:   {s['gif']}")
    print(f"fig7:  {s['fig7_png']}")
    print(f"views: {s['views_png']}")


DEFAULT_EPISODES = {"gs2": 120, "gs3": 80, "gs3-moving": 40, "ped": 40, "close": 40,
                    "doorway": 400, "onpolicy": 240}


def _generate(args: argparse.Namespace) -> None:
    from vunet_gym.datasets.generate import GenConfig, generate

    episodes = args.episodes or DEFAULT_EPISODES[args.kind]
    cfg = GenConfig(args.kind, args.out, episodes, args.steps, args.seed, args.buildings,
                    args.depth, args.physics, args.looks, args.shield_weights)
    workers = args.workers or (2 if args.backend == "local" else None)
    s = generate(cfg, workers=workers, splits=tuple(args.splits.split(",")),
                 overwrite=args.overwrite, backend=args.backend, address=args.ray_address)
    print(f"{args.kind}: {s['generated']} episode(s) generated, {s['skipped']} already there; "
          f"{s['frames_generated']} frames in {s['seconds']:.1f} s "
          f"({s['frames_per_s']:.1f} frames/s, {s['backend']} x {s['workers']}); "
          f"{s['total_episodes']} episodes under {args.out}")


def _data_stats(args: argparse.Namespace) -> None:
    import os

    from vunet_gym.datasets.stats import data_stats, format_stats

    montage = args.montage or os.path.join(args.dir, "montage.png")
    print(format_stats(data_stats(args.dir, montage=montage)))


def _train(args: argparse.Namespace) -> None:
    from vunet_gym.training import distributed
    from vunet_gym.training.recipes import default_weights_dir, train_model

    if args.publish and args.weights_dir is not None:
        raise SystemExit("vunet-gym train: give --publish or --weights-dir, not both")
    weights_dir = args.weights_dir or default_weights_dir(args.runs, args.publish)
    with distributed.session():  # torchrun's process group, if started by torchrun
        card = train_model(args.name, args.data, runs=args.runs, weights_dir=weights_dir,
                           width=args.width, epochs=args.epochs, gan_epochs=args.gan_epochs,
                           batch_size=args.batch_size, max_steps_per_epoch=args.max_steps,
                           lr=args.lr, bf16=False if args.fp32 else None, seed=args.seed,
                           transplant=args.transplant, edge_weight=args.edge_weight,
                           edges=args.edges, full_res=args.full_res,
                           footprint_weight=args.footprint_weight,
                           people_head=args.people_head, aligned=args.aligned,
                           extra_kinds=args.extra_kinds,
                           init_from=args.init_from, aggregate=args.aggregate,
                           aggregate_repeat=args.aggregate_repeat,
                           miss_repeat=args.miss_repeat, restart=args.restart)
        if not distributed.is_main():
            return
    for stage, r in card["training"].items():
        print(f"{stage}: {r['steps']} steps, {r['epochs']} epochs in {r['seconds']:.0f} s, "
              f"best validation {r['best_val']} (epoch {r['best_epoch']})")
    print(f"weights: {card['weights']}")


def _evaluate(args: argparse.Namespace) -> None:
    from vunet_gym.evaluation.tables import evaluate, format_tables

    results = evaluate(args.data, args.out, weights_dir=args.weights_dir,
                       per_class=args.per_class, seed=args.seed,
                       synthesis=not args.traversability_only)
    print(format_tables(results))
    print(f"tables:  {args.out}/tables.md, {args.out}/tables.json")
    if not args.traversability_only:
        print(f"figures: {args.out}/fig5_static.png, {args.out}/fig5_dynamic.png")


def _bench(args: argparse.Namespace) -> None:
    if args.what == "rl":
        from vunet_gym.bench.rl import bench_rl, format_bench_rl

        result = bench_rl(envs=args.envs, steps=args.steps)
        print(json.dumps(result) if args.json else format_bench_rl(result))
    if args.what == "shield":
        from vunet_gym.bench.shield import bench_shield, format_bench_shield

        result = bench_shield(profile=args.profile)
        print(json.dumps(result) if args.json else format_bench_shield(result))
    if args.what == "data":
        from vunet_gym.bench.data import bench_data

        result = bench_data(episodes=args.episodes, backend=args.backend)
        if args.json:
            print(json.dumps(result))
            return
        print(f"{result['cpu']} ({result['isa']})")
        if args.backend == "local":
            for n in (1, 2):
                print(f"gs2 generation, {n} worker(s): {result[f'frames_per_s_{n}']:.1f} "
                      f"frames/s, dynamic reference {result[f'dynamic_frames_per_s_{n}']:.1f} "
                      f"(x{result[f'physics_speedup_{n}']:.2f})")
            print("target: >= 60 frames/s with 2 workers")
            return
        for name in ("local", "ray"):
            print(f"gs2 generation, {name}: {result[f'frames_per_s_{name}_1']:.1f} frames/s "
                  f"with 1 worker, {result[f'frames_per_s_{name}_2']:.1f} with 2 "
                  f"(x{result[f'scaling_{name}']:.2f})")
        print(f"ray / local with 2 workers: {result['ray_vs_local_2']:.0%} (target >= 90 %); "
              f"same bytes: {result['identical']}; Ray start-up "
              f"{result['ray_startup_s_2']:.1f} s (not counted)")
    if args.what == "physics":
        from vunet_gym.bench.physics import format_agreement, physics_agreement

        result = physics_agreement(buildings=args.buildings)
        print(json.dumps(result) if args.json else format_agreement(result))
    if args.what == "world":
        from vunet_gym.bench.world import bench_world, format_bench_world

        result = bench_world(frames=args.frames, people=args.people)
        print(json.dumps(result) if args.json else format_bench_world(result))


def build_parser() -> argparse.ArgumentParser:
    from vunet_gym.cli.shields import csv_choices
    from vunet_gym.datasets.splits import KINDS

    parser = argparse.ArgumentParser(
        prog="vunet-gym",
        description="Simulated camera-only safety for mobile robots (VUNet / GONet in pybullet). "
        "Units: metres, seconds, radians; twists are [v m/s, omega rad/s].")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="a shielded reckless teleoperator among crossing people "
                          "with the shipped weights: video, GIF, Fig. 7-like PNG, camera views")
    demo.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    demo.add_argument("--steps", type=int, default=60,
                      help="most control periods of 1/3 s to drive; the episode also ends at "
                      "the goal or on a collision or fall (default: 60 = 20 s)")
    demo.add_argument("--seed", type=int, default=None,
                      help="reset seed: start pose, goal, people (default: the demo scene's)")
    demo.add_argument("--building", type=int, default=None,
                      help="building seed (default: the demo scene's)")
    demo.add_argument("--driver", default="reckless",
                      choices=["reckless", "commuter", "careful", "noisy"],
                      help="scripted teleoperator; reckless: full speed at the nearest obstacle "
                      "or person, turning a while when held; commuter: full speed along the "
                      "shortest path to the goal, ignoring people (default: reckless)")
    demo.add_argument("--shield", default=None, choices=["floor", "vunet", "vunet-gonet"],
                      help="multi-path shield: floor (one-shot future floor maps + footprint "
                      "geometry), vunet (VUNet + FloorNet footprints) or vunet-gonet (VUNet + "
                      "GONet, the paper's) (default: the demo's, apps.demo.DEMO_SHIELD)")
    demo.add_argument("--threads", type=int, default=1,
                      help="torch threads for the shield's nets (default: 1; two on two cores "
                      "shared with other jobs were several times slower)")
    demo.set_defaults(func=_demo)

    gen = sub.add_parser("generate", help="generate a synthetic GO-Stanford-style data set "
                         "(resumable: rerun the same command to finish it)")
    gen.add_argument("kind", choices=list(DEFAULT_EPISODES),
                     help="gs2: robot moving in static buildings; gs3: fixed robot watching "
                     "people; gs3-moving: robot moving among people; ped: people crossing; "
                     "close: close calls, a reckless driver held by the floor shield; "
                     "doorway: a careful driver through doors between rooms of unlike floors; "
                     "onpolicy: the floor shield's own false stops and misses against the "
                     "oracle, every driver, scenario and mode (train ... --aggregate OUT)")
    gen.add_argument("--out", required=True, help="data set folder (episodes go in OUT/KIND/)")
    gen.add_argument("--episodes", type=int, default=None,
                     help=f"episodes (default per kind: {DEFAULT_EPISODES})")
    gen.add_argument("--steps", type=int, default=100,
                     help="frames per episode at 1/3 s (default: 100); fewer if it ends early")
    gen.add_argument("--seed", type=int, default=0,
                     help="run seed: buildings, splits and episodes (default: 0); another seed's "
                     "episodes are named KIND_sSEED_INDEX.h5, so runs can share a folder")
    gen.add_argument("--buildings", type=int, default=40,
                     help="building pool size, split 70/15/15 by building (default: 40)")
    gen.add_argument("--workers", type=int, default=None,
                     help="episodes at once: local processes (default: 2), or Ray tasks in "
                     "flight (default: every CPU of the Ray cluster)")
    add_backend_arguments(gen)
    gen.add_argument("--physics", choices=["kinematic", "dynamic"], default="kinematic",
                     help="the world's physics: kinematic (default; swept-disc contacts) or "
                     "dynamic (the 240 Hz rigid-body reference)")
    gen.add_argument("--looks", choices=["default", "varied"], default="default",
                     help="the buildings' surfaces: default (the evaluation's) or varied (the "
                     "same buildings with every floor, wall and furniture piece, rugs and the "
                     "lighting drawn anew: domain randomization for training data)")
    gen.add_argument("--depth", action="store_true", help="also store the Kinect-like depth "
                     "(reruns episodes stored without it; their images come out identical)")
    gen.add_argument("--shield-weights", default=None, metavar="WEIGHTS",
                     help="close, onpolicy: the floor shield's FloorNet-future file (default: "
                     "the shipped one); aggregation rounds pass the last round's net")
    gen.add_argument("--splits", default="train,val,test",
                     help="only episodes of these building splits (default: train,val,test)")
    gen.add_argument("--overwrite", action="store_true",
                     help="regenerate episodes made with other --steps / --buildings (without "
                     "it such a rerun is refused and names the settings)")
    gen.set_defaults(func=_generate)

    from vunet_gym.provenance import WEIGHTS_DIR
    from vunet_gym.training.recipes import AGGREGATE_REPEAT, NAMES

    train = sub.add_parser("train", help="train a model on the generated data and save its "
                           "safetensors weights + JSON card (resumable: rerun to continue); "
                           "data-parallel under torchrun --nproc-per-node N $(which vunet-gym) "
                           "train NAME (--batch-size is the global batch)")
    train.add_argument("name", choices=NAMES, help="snet (ED+S), dnet (U-net+S+M, needs snet), "
                       "gonet, gonet-t (GONet-t's LSTM classifier on the trained gonet), "
                       "floornet (the dense drivable-floor estimator, on real frames and VUNet's "
                       "predictions), floornet-future (two frames -> the floor now and 4 periods "
                       "ahead, in the current view; floornet-future-wide: the same at width 24, "
                       "the floor shield's multi-path net), or a baseline of Tables I/II")
    train.add_argument("--data", default="data", help="data set folder (default: data)")
    train.add_argument("--runs", default="runs", help="checkpoints and TensorBoard logs go in "
                       "RUNS/NAME (default: runs)")
    train.add_argument("--weights-dir", default=None, type=str,
                       help="where the weights are saved, and where dnet / gonet-t find the "
                       "snet / gonet they build on (default: RUNS/weights)")
    train.add_argument("--publish", action="store_true",
                       help="save into the source checkout's shipped weights folder instead, "
                       f"replacing the shipped file ({WEIGHTS_DIR}); refused where vunet_gym "
                       "is an installed package, not a source checkout (give --weights-dir)")
    train.add_argument("--restart", action="store_true",
                       help="start afresh instead of resuming RUNS/NAME's checkpoints (a resume "
                       "with other settings is refused and names them)")
    train.add_argument("--width", type=int, default=None, help="first-layer channels "
                       "(default: 16 for gonet and floornet, 8 for the others; the paper: 64; "
                       "gonet-t: gonet's)")
    train.add_argument("--epochs", type=int, default=10, help="epochs (default: 10)")
    train.add_argument("--gan-epochs", type=int, default=None,
                       help="gonet: epochs of the GAN stage (default: --epochs; the inverse "
                       "generator takes --epochs, the classifier at most 20 x --epochs)")
    train.add_argument("--transplant", type=float, default=0.0, metavar="P",
                       help="floornet, floornet-future: the share of frames whose floor past a "
                       "random ground line is another frame's (floor transplants; default: 0, "
                       "as the shipped weights)")
    train.add_argument("--edge-weight", type=float, default=0.0, metavar="W",
                       help="floornet, floornet-future: extra loss weight of the pixels within "
                       "2 px of the label's floor edges within 1.5 m of the robot (default: 0)")
    train.add_argument("--edges", choices=("label", "people"), default="label",
                       help="floornet-future: the edges --edge-weight weights: every label edge, "
                       "or only those at people's discs (needs data generated with the people's "
                       "positions; default: label)")
    train.add_argument("--full-res", action="store_true",
                       help="floornet, floornet-future: a decoder that reaches full resolution, "
                       "the input as its last skip (default: off, as the shipped weights: the "
                       "maps are upsampled from half resolution)")
    train.add_argument("--footprint-weight", type=float, default=0.0, metavar="W",
                       help="floornet, floornet-future: weight of a second loss on the lowest "
                       "pixel of the robot's footprints along 15 held twists, the quantity the "
                       "floor shield thresholds (default: 0)")
    train.add_argument("--people-head", action="store_true",
                       help="floornet-future, floornet-future-wide: maps of people's discs beside "
                       "the floor's, combined into the maps the shield reads (needs data "
                       "generated with the people's positions; default: off)")
    train.add_argument("--aligned", action="store_true",
                       help="floornet-future, floornet-future-wide: resample the previous frame "
                       "into the current view through the floor plane by the measured twist "
                       "before the net, so that what stands above the floor shows its motion "
                       "parallax (default: off)")
    train.add_argument("--extra-kinds", type=csv_choices(KINDS), default=(),
                       metavar="KIND[,KIND]",
                       help="floornet-future, floornet-future-wide: also train on every training "
                       "frame of these data kinds (e.g. doorway; validation unchanged)")
    train.add_argument("--init-from", default=None, metavar="WEIGHTS",
                       help="floornet-future, floornet-future-wide: fine-tune these trained "
                       "weights of the same width (e.g. the shipped "
                       "vunet_gym/weights/floornet-future.safetensors), which may lack the "
                       "people head (default: train from scratch)")
    train.add_argument("--aggregate", type=lambda v: tuple(v.split(",")), default=(),
                       metavar="DIR[,DIR]",
                       help="floornet-future, floornet-future-wide: also train on the frames "
                       "at which the shield was wrong in these folders of onpolicy data "
                       "(vunet-gym generate onpolicy; one folder per aggregation round)")
    train.add_argument("--aggregate-repeat", type=int, default=AGGREGATE_REPEAT,
                       help=f"times an epoch holds each aggregated frame (default: "
                       f"{AGGREGATE_REPEAT})")
    train.add_argument("--miss-repeat", type=int, default=None,
                       help="times an epoch holds each aggregated miss (default: "
                       "--aggregate-repeat; misses are 10-40x rarer than false stops)")
    train.add_argument("--batch-size", type=int, default=80, help="examples per step "
                       "(default: 80, the paper's)")
    train.add_argument("--max-steps", type=int, default=None,
                       help="cap on optimiser steps per epoch (default: the whole data set)")
    train.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate "
                       "(default: 1e-4, the paper's)")
    train.add_argument("--fp32", action="store_true", help="train in float32 (default: bf16 "
                       "autocast where the device runs bfloat16 natively: CUDA, AMX or "
                       "AVX512-BF16 CPUs; float32 elsewhere)")
    train.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    train.set_defaults(func=_train)

    ev = sub.add_parser("evaluate", help="the paper's Tables I and II, future traversability "
                        "1-4 steps ahead and Fig. 5, on the held-out (test) buildings")
    ev.add_argument("--data", default="data", help="data set folder (default: data)")
    ev.add_argument("--out", default="out/eval", help="output folder (default: out/eval)")
    ev.add_argument("--weights-dir", default=WEIGHTS_DIR, type=str,
                    help="weights to evaluate (default: the shipped ones)")
    ev.add_argument("--per-class", type=int, default=200,
                    help="balanced traversability set size per class (default: 200)")
    ev.add_argument("--seed", type=int, default=0, help="selection seed (default: 0)")
    ev.add_argument("--traversability-only", action="store_true",
                    help="only the traversability rows (GONet, FloorNet, k steps ahead, the "
                    "floor maps' IoU), not Tables I/II's view synthesis or the figures")
    ev.set_defaults(func=_evaluate)

    stats = sub.add_parser("data-stats", help="counts per split and kind, label balance, twist "
                           "ranges, and a montage PNG of sample frames")
    stats.add_argument("dir", help="data set folder given to `generate --out`")
    stats.add_argument("--montage", default=None, help="PNG path (default: DIR/montage.png)")
    stats.set_defaults(func=_data_stats)

    bench = sub.add_parser("bench", help="benchmarks that print their figures")
    bench.add_argument("what", choices=["world", "data", "shield", "rl", "physics"],
                       help="rl: train-rl's env-steps/s over --envs sub-envs unshielded (with and "
                       "without the camera), with a floor shield per sub-env and with one "
                       "batched vector shield; "
                       "world: camera frame time and step rate; data: generation rate; "
                       "shield: one shield decision's latency; physics: the kinematic physics' "
                       "collisions, falls and poses against the 240 Hz dynamic reference")
    bench.add_argument("--episodes", type=int, default=4,
                       help="data: gs2 episodes per worker count (default: 4)")
    bench.add_argument("--frames", type=int, default=60, help="frames to time (default: 60)")
    bench.add_argument("--envs", type=int, default=8, help="rl: sub-envs (default: 8)")
    bench.add_argument("--steps", type=int, default=30,
                       help="rl: vector steps per configuration, the first untimed (default: 30)")
    bench.add_argument("--people", type=int, default=5, help="walking people (default: 5)")
    bench.add_argument("--profile", type=int, default=0,
                       help="shield: also profile N multi-path decisions and list the ops that "
                       "take the most time (default: 0, none)")
    bench.add_argument("--backend", choices=["local", "ray"], default="local",
                       help="data: ray also times a local Ray with 1 and 2 CPUs beside the "
                       "local pool on the same job and checks the bytes match (default: local)")
    bench.add_argument("--buildings", type=int, default=30,
                       help="physics: buildings driven by each driver (default: 30)")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.set_defaults(func=_bench)

    from vunet_gym.cli.shields import add_shield_commands

    add_shield_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; a bad argument or setting (ValueError, FileNotFoundError) or an
    output folder another run holds (``files.FolderInUse``) prints one line naming it and
    returns 2."""
    from vunet_gym.files import FolderInUse

    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (ValueError, FileNotFoundError, FolderInUse) as err:
        print(f"vunet-gym {args.command}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
