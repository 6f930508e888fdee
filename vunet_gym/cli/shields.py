"""Shield subcommands of ``vunet-gym`` (eval-shield, train-rl, teleop); ``bench shield`` is in
``cli.py``."""

from __future__ import annotations

import argparse

SHIELD_KWARGS_HELP = ("p_min 0.5 (traversable-probability threshold; floor: 0.8 in multi-path, "
                      "0.7 in early warning, chosen on the validation buildings), horizon 4 "
                      "periods of "
                      "1/3 s, paths at v_max 0.5 m/s with omega in {1, 0.5, 0, -0.5, -1} rad/s")


def csv_choices(valid: tuple[str, ...]):
    """An argparse ``type``: a non-empty comma-separated subset of ``valid``, as a tuple."""
    def parse(text: str) -> tuple[str, ...]:
        items = tuple(x.strip() for x in text.split(",") if x.strip())
        bad = [x for x in items if x not in valid]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"expected a comma-separated subset of {valid}, "
                                             f"got {text!r}")
        return items
    return parse


def _pct(x: float | None, spec: str = ".0%") -> str:
    return "-" if x is None else format(x, spec)


def _thresholds(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected comma-separated thresholds, got {text!r}") \
            from err


def _eval_shield(args: argparse.Namespace) -> None:
    from vunet_gym.evaluation.closed_loop import EvalConfig, run_eval

    cfg = EvalConfig(out=args.out, scenarios=args.scenarios, drivers=args.drivers,
                     shields=args.shields, episodes=args.episodes, max_steps=args.max_steps,
                     seed=args.seed, split=args.split, mode=args.mode, p_min=args.p_min,
                     depth_threshold=args.depth_threshold, fit_frames=args.fit_frames,
                     floor_weights=args.floor_weights,
                     extra={k: v for k, v in (("stop_steps", args.stop_steps),
                                              ("steer_steps", args.steer_steps),
                                              ("p_creep", args.p_creep)) if v is not None})
    if args.sweep_p_min:
        from vunet_gym.evaluation.operating_curve import sweep_p_min

        if args.backend != "local":
            raise ValueError("--sweep-p-min runs on the local backend only (--workers N)")
        curves = sweep_p_min(cfg, args.sweep_p_min, workers=args.workers or 1,
                             alpha=args.miss_rate, max_false_stops=args.max_false_stops)
        for shield, points in curves["curves"].items():
            print(f"{shield:11s} " + "  ".join(
                f"p_min {p['p_min']:g}: avoided {_pct(p['avoided'])}, false stops "
                f"{_pct(p['false_stop_rate'], '.1%')}" for p in points))
        for shield, pick in curves["calibration"].items():
            print(f"{shield:11s} miss-rate bounds at {pick['confidence']:.1%} each: " + "  ".join(
                f"p_min {p['p_min']:g}: {p['misses']}/{p['episodes']} <= {p['bound']:.1%}"
                for p in pick["points"]))
            print(f"{shield:11s} calibrated p_min {pick['p_min']:g} ({pick['rule']}): it "
                  f"promises a miss rate <= {pick['bound']:.1%}")
        print(f"curves: {curves['json']} and {curves['plot']}")
        return
    from vunet_gym.evaluation.report import with_ci, worst_building

    report = run_eval(cfg, workers=args.workers or (1 if args.backend == "local" else None),
                      backend=args.backend, address=args.ray_address)
    print(f"depth threshold {report['depth_threshold']['threshold']:.2f} m")
    for r in report["results"]:
        if r["shield"] == "none":
            print(f"{r['scenario']:11s} {r['driver']:8s} none    {r['violations']:3d} collisions "
                  f"+ falls in {r['episodes']} episodes")
            continue
        lead = "-" if r["lead_time_s"] is None else f"{r['lead_time_s']:.1f} s"
        print(f"{r['scenario']:11s} {r['driver']:8s} {r['shield']:7s} {r['violations']:3d} "
              f"(avoided {with_ci(r['avoided'], r['avoided_ci'])}), goals "
              f"{with_ci(r['success_rate'], r['success_ci'])}, false stops "
              f"{with_ci(r['false_stop_rate'], r['false_stop_ci'], '.1%')} of steps, lead time "
              f"{lead} ({r['lead_misses']} missed); worst building {worst_building(r)}")
    print(f"tables: {report['markdown']} and {report['json']}; plot: {report['plot']}")


def _train_rl(args: argparse.Namespace) -> None:
    from vunet_gym.training.rl import RLConfig, train_rl
    from vunet_gym.training.rl_report import compare_runs

    if args.compare:
        report = compare_runs(args.out)
        if not report:
            raise SystemExit(f"no finished train-rl run under {args.out}")
        with open(report["markdown"]) as f:
            print(f.read(), end="")
        print(f"table: {report['markdown']} and {report['json']}; plot: {report['plot']}")
        return

    cfg = RLConfig(shield=args.shield, steps=args.steps, out=args.out, seed=args.seed,
                   scenario=args.scenario, mode=args.mode, p_min=args.p_min,
                   intervention_penalty=args.intervention_penalty, stop_turn=args.stop_turn,
                   eval_episodes=args.eval_episodes, eval_every=args.eval_every,
                   envs=args.envs, batched=args.batched, subproc=args.subproc,
                   lagrangian=args.lagrangian, cost_limit=args.cost_limit,
                   lambda_lr=args.lambda_lr)
    s = train_rl(cfg)
    lag = f", lambda {s['lambda']:.3g}" if args.lagrangian else ""
    print(f"PPO{'-Lag' if args.lagrangian else ''} with shield {s['shield']}{lag}: "
          f"{s['timesteps']} steps ({s['steps_per_s']:.1f} "
          f"steps/s), {s['episodes']} episodes, {s['cumulative_cost']:.0f} collisions + falls "
          f"during training; success {s['training_success_rate_last_20pct']:.0%} (last 20 % of "
          f"training), {s['eval']['success_rate']:.0%} on {s['eval']['episodes']} held-out "
          f"episodes")
    print(f"log: {args.out}/{s['run']}/log.csv; comparison: {args.out}/train_rl.md, .json "
          f"and .png")


def _teleop(args: argparse.Namespace) -> None:
    from vunet_gym.apps.teleop import run_teleop

    run_teleop(args.scenario, args.shield, args.mode, args.seed, args.fps)


def add_shield_commands(sub: argparse._SubParsersAction) -> None:
    """Register the shield subcommands (eval-shield, train-rl, teleop) on ``sub``."""
    from vunet_gym.cli.main import add_backend_arguments
    from vunet_gym.datasets.splits import EVAL_SPLITS
    from vunet_gym.envs.drivers import EVAL_STYLES as DRIVERS
    from vunet_gym.envs.registration import SCENARIOS
    from vunet_gym.evaluation.closed_loop import SHIELD_NAMES

    ev = sub.add_parser(
        "eval-shield", help="closed-loop evaluation: scenario x driver x shield on held-out "
        "buildings (resumable: rerun the same command to finish it)",
        description="Drive seeded episodes with scripted teleoperators and report collisions, "
        "falls, collisions avoided, false stops, alarm lead time, distance and time to goal. "
        f"Shield defaults: {SHIELD_KWARGS_HELP}.")
    ev.add_argument("--out", default="out/eval_shield", help="output folder "
                    "(default: out/eval_shield)")
    ev.add_argument("--scenarios", type=csv_choices(tuple(SCENARIOS)), default=tuple(SCENARIOS),
                    help="comma-separated (default: all: Static,Pedestrians,Crossing)")
    ev.add_argument("--drivers", type=csv_choices(DRIVERS), default=DRIVERS,
                    help="comma-separated (default: careful,reckless,noisy)")
    ev.add_argument("--shields", type=csv_choices(SHIELD_NAMES), default=SHIELD_NAMES,
                    help="comma-separated (default: none,floor,vunet,vunet-gonet,depth,oracle; "
                    "floor: one-shot future floor maps + footprint geometry, vunet: VUNet + "
                    "FloorNet footprints, vunet-gonet: VUNet + GONet as in the paper, depth: the "
                    "Kinect-style depth threshold, oracle: privileged look-ahead)")
    ev.add_argument("--episodes", type=int, default=20, help="episodes per cell (default: 20)")
    ev.add_argument("--max-steps", type=int, default=150,
                    help="control periods of 1/3 s per episode (default: 150 = 50 s)")
    ev.add_argument("--seed", type=int, default=0,
                    help="episode i uses seed 1000 * SEED + i (default: 0)")
    ev.add_argument("--split", choices=EVAL_SPLITS, default="test",
                    help="buildings to drive: pool, the 60 buildings no data set or tuning uses "
                    "(for reported figures); tune, 60 other such buildings, for choosing "
                    "shield parameters; test, the default data sets' 6 held-out buildings; or "
                    "val, their 6 validation buildings (default: test)")
    ev.add_argument("--mode", choices=("multipath", "early_warning"), default="multipath",
                    help="shield mode (default: multipath)")
    ev.add_argument("--p-min", type=float, default=None, help="traversable-probability "
                    "threshold of every shield (default: each shield's own: the paper's 0.5, "
                    "floor's 0.8 in multi-path and 0.7 in early warning)")
    ev.add_argument("--p-creep", type=float, default=None, help="the creep's threshold after "
                    "a hold, at most p_min (default: each shield's own: p_min, the floor "
                    "shield's 0.5)")
    ev.add_argument("--stop-steps", type=int, default=None,
                    help="stop window p(t) .. p(t + N) (default: the shield's, "
                    "shields.base.STOP_STEPS)")
    ev.add_argument("--steer-steps", type=int, default=None,
                    help="multi-path: window p(t) .. p(t + N) a path must clear to replace an "
                    "unsafe proposal (default: the horizon, 4)")
    ev.add_argument("--floor-weights", default=None, metavar="FILE",
                    help="the floor shield's FloorNet-future weights (.safetensors, e.g. from "
                    "vunet-gym train floornet-future; default: the shipped ones of --mode)")
    ev.add_argument("--depth-threshold", type=float, default=None,
                    help="depth shield corridor length in metres (default: fit on validation "
                    "buildings, cached in OUT/depth_threshold.json)")
    ev.add_argument("--fit-frames", type=int, default=600,
                    help="validation frames for the depth threshold fit (default: 600)")
    ev.add_argument("--sweep-p-min", type=_thresholds, default=(),
                    help="comma-separated thresholds, e.g. 0.3,0.4,0.5,0.6: run the careful and "
                    "reckless drivers at each (into OUT/p_min-<value>/) and write each shield's "
                    "operating curve, avoided against false stops, to OUT/operating_curve.json "
                    "and .png (pick the point on --split val)")
    from vunet_gym.evaluation.calibration import ALPHA, MAX_FALSE_STOPS

    ev.add_argument("--miss-rate", type=float, default=ALPHA,
                    help="with --sweep-p-min: the reckless driver's miss rate to certify "
                    f"(default: {ALPHA:g}; vunet_gym.evaluation.calibration)")
    ev.add_argument("--max-false-stops", type=float, default=MAX_FALSE_STOPS,
                    help="with --sweep-p-min: the careful driver's false stops per step a pick "
                    f"may cost when no threshold is certified (default: {MAX_FALSE_STOPS:g})")
    ev.add_argument("--workers", type=int, default=None,
                    help="cells at once: local processes (default: 1), or Ray tasks in flight "
                    "(default: every CPU of the Ray cluster)")
    add_backend_arguments(ev)
    ev.set_defaults(func=_eval_shield)

    rl = sub.add_parser(
        "train-rl", help="PPO goal reaching with a shield in the loop (resumable)",
        description="Stable-Baselines3 PPO; the policy sees goal distance/bearing, the measured "
        "twist and a coarse depth range scan; the shield sees the camera. Logs cumulative cost "
        "(collisions + falls), return and success, and compares every run under OUT.")
    rl.add_argument("--shield", choices=SHIELD_NAMES, default="none",
                    help="shield in the loop (default: none)")
    rl.add_argument("--steps", type=int, default=8000,
                    help="environment steps of 1/3 s over all sub-envs, rounded up to whole PPO "
                    "rollouts of 512 per sub-env (default: 8000)")
    rl.add_argument("--envs", type=int, default=1,
                    help="sub-envs stepped together, in this process (default: 1)")
    rl.add_argument("--batched", action="store_true",
                    help="one vector shield over the sub-envs: the floor shield scores them all "
                    "in one FloorNet call per step, with the per-env shield's decisions")
    rl.add_argument("--subproc", action="store_true",
                    help="step each sub-env in its own worker process (SubprocVecEnv): the same "
                    "episodes on more cores; may change on resume")
    rl.add_argument("--lagrangian", action="store_true",
                    help="PPO-Lag: reward - lambda * cost (collisions + falls), lambda <- max(0, "
                    "lambda + LAMBDA_LR * (mean episode cost - COST_LIMIT)) after each rollout; "
                    "the run goes in OUT/<shield>-lagrangian-seed<seed>/")
    rl.add_argument("--cost-limit", type=float, default=0.0,
                    help="PPO-Lag: target mean cost per episode (default: 0)")
    rl.add_argument("--lambda-lr", type=float, default=0.05,
                    help="PPO-Lag: lambda's step per unit of excess episode cost (default: 0.05)")
    rl.add_argument("--out", default="out/rl",
                    help="runs go in OUT/<method>-seed<seed>/ (<shield>, "
                    "<shield>-lagrangian for PPO-Lag, then -penalty<p> for an intervention "
                    "penalty and -turn<w> for a stop turn; default: out/rl). A rerun resumes from "
                    "OUT/<run>/state.json and the model-<steps>.zip it names; SB3's "
                    "PPO.load unpickles that file, so point --out only at runs of your own: a "
                    "model whose SHA-256 is not the one state.json records is refused")
    rl.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    rl.add_argument("--compare", action="store_true",
                    help="train nothing: rewrite OUT/train_rl.md, .json and .png from the "
                    "finished runs under OUT (mean and min-max over each method's seeds)")
    rl.add_argument("--scenario", choices=tuple(SCENARIOS), default="Static",
                    help="environment (default: Static)")
    rl.add_argument("--mode", choices=("multipath", "early_warning"), default="multipath",
                    help="shield mode (default: multipath)")
    rl.add_argument("--p-min", type=float, default=None, help="the shield's traversable-"
                    "probability threshold (default: the shield's own: the paper's 0.5, "
                    "floor's 0.8 in multi-path and 0.7 in early warning)")
    rl.add_argument("--intervention-penalty", type=float, default=0.0,
                    help="reward subtracted per intervened step (default: 0)")
    rl.add_argument("--stop-turn", type=float, default=0.0,
                    help="rad/s: the shield's stops turn on the spot at least this fast, in the "
                    "policy's turning direction (left when it goes straight), so a policy stopped "
                    "before an obstacle turns away from it (default: 0, the proposed turn)")
    rl.add_argument("--eval-episodes", type=int, default=10,
                    help="held-out episodes per evaluation (default: 10)")
    rl.add_argument("--eval-every", type=int, default=0,
                    help="steps between held-out evaluations, logged in OUT/<run>/eval.csv and "
                    "TensorBoard (default: 0, only at the end)")
    rl.set_defaults(func=_train_rl)

    from vunet_gym.apps.teleop import DEFAULT_SHIELD, V_FORWARD, V_REVERSE, W_TURN
    from vunet_gym.shields.floor_shield import FLOOR_P_MIN
    from vunet_gym.shields.registry import PAPER_P_MIN

    tp = sub.add_parser(
        "teleop", help="drive with the keyboard, shield in the loop (needs pygame and a display)",
        description=f"Arrow keys: up = {V_FORWARD} m/s forward, down = {V_REVERSE} m/s reverse "
        f"(the fastest a shield passes: the camera looks ahead only), left/right = turn at "
        f"{W_TURN} rad/s; space stops, r resets, q or Esc quits. The shield runs at its own "
        f"p_min (floor: {FLOOR_P_MIN['multipath']} in multi-path, "
        f"{FLOOR_P_MIN['early_warning']} in early warning; the others: {PAPER_P_MIN}).")
    tp.add_argument("--scenario", choices=tuple(SCENARIOS), default="Crossing",
                    help="environment (default: Crossing)")
    tp.add_argument("--shield", choices=SHIELD_NAMES, default=DEFAULT_SHIELD,
                    help=f"shield in the loop, or none (default: {DEFAULT_SHIELD})")
    tp.add_argument("--mode", choices=("multipath", "early_warning"), default="multipath",
                    help="shield mode (default: multipath)")
    tp.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    tp.add_argument("--fps", type=float, default=3.0,
                    help="control rate in Hz (default: 3, the env's)")
    tp.set_defaults(func=_teleop)
