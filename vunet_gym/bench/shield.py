"""``vunet-gym bench shield``: latency of one VUNetShield decision on real env frames, on the
runtime this machine picks (``vunet_gym.models.runtime``), and what that runtime does to the
decisions.

Figures, medians over the same frames of a Crossing scene (careful driver, a held-out
building; the naive one over the first ``naive_decisions`` of them), for each entry of
``SHIELDS`` (key prefix "" = VUNet + GONet, "floornet_" = VUNet + FloorNet footprints,
"floor_" = the floor shield: one two-frame FloorNet pass and footprint geometry, no rollout):

- ``multipath_ms``: one multi-path decision with every row rolled out (eager: the proposed
  action, its two slowed versions and 5 paths, x 4 steps, one ``VUNet.predict`` and one scoring
  call; the real frames encoded once for all paths, the paths as one batch): a lazy decision's
  worst case;
- ``multipath_safe_ms``: the lazy decision (the default, ``Shield.lazy_paths``) when the proposal
  is safe (only its row rolled out), ``multipath_lazy_ms`` the lazy one over all frames;
- ``early_warning_ms``: one early-warning decision as it runs by default, lazily (the riskiest
  future, 4 steps; the creep row only in a hold, which timed frames are not);
- ``naive_multipath_ms``: the multi-path decision done naively: float32 eager source modules,
  each path rolled out on its own with the authors' loop (three SNet calls, each with a fresh
  encoder pass, and DNet per step) and GONet called once per image; ``{prefix}speedup`` =
  naive / ``{prefix}multipath_ms`` (``speedup``: VUNet + GONet's, ``floor_speedup``: the floor
  shield's).

``cpu``, ``isa``, ``runtime`` and ``precision`` say where and how it ran. ``agreement`` is the
share of the timed (lazy multi-path and early-warning) decisions of all entries identical
(executed action, source, alarm, stop) to float32 eager torch on the same frames, and
``max_prob_diff_fp32`` the largest |p - p_fp32| over their scored entries; ``max_prob_diff`` is
the largest |p - p_naive| (runtime numerics against the naive float32 loop). Where ONNX Runtime
is installed and not the runtime picked, ``onnxruntime`` holds the same eager multi-path /
early-warning medians with GONet and FloorNet on it (VUNet stays on torch) and its agreement
over the first ``naive_decisions`` frames, so a machine shows whether it would pay. With
``profile``, ``profile`` lists the ops that take the most time in a multi-path decision
(torch.profiler: self CPU time and calls per decision). The shipped weights are used when
present, else randomly initialised nets (``weights`` says which; latency does not depend on the
weights).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from vunet_gym.datasets.splits import split_buildings
from vunet_gym.models import runtime as rt
from vunet_gym.models.cpu import cpu_isa, cpu_model
from vunet_gym.models.floornet import FloorNetModel
from vunet_gym.models.gonet import GONetModel
from vunet_gym.models.images import to_model
from vunet_gym.models.inference import bf16_supported
from vunet_gym.models.pretrained import FLOORNET_WIDTH, FloorNet, GONet, VUNet
from vunet_gym.models.vunet import VUNetModel
from vunet_gym.provenance import shipped_weights

TARGETS_MS = {"multipath_ms": 50.0, "early_warning_ms": 15.0}
MODES = ("multipath", "early_warning")
DECISION_KEYS = ("executed", "source", "alarm", "stop")  # what "identical decisions" compares
FP32 = rt.Runtime("torch-fp32", "fp32")  # the reference


@dataclass
class Nets:
    """The torch nets the benchmarked shields use (``weights``: "shipped" or "random-init") and
    the ``runtime`` they run on; ``scorers``: GONet and FloorNet as the shields call them there
    (``runtime.on_runtime``)."""

    vunet: VUNet
    gonet: GONet
    floornet: FloorNet
    futures: dict[str, FloorNet]  # the floor shield's two-frame FloorNet of each mode
    weights: str
    runtime: rt.Runtime

    def __post_init__(self) -> None:
        self.scorers = {"gonet": rt.on_runtime(self.gonet, self.runtime),
                        "floornet": rt.on_runtime(self.floornet, self.runtime)}


def _nets(width: int | None, runtime: rt.Runtime) -> Nets:
    """The shipped nets (``width`` None, if present; else the API's default width) or random-init
    nets of ``width`` (seeded: the same on every runtime), at ``runtime``'s precision."""
    from vunet_gym.shields.floor_shield import FLOOR_WEIGHTS

    precision = runtime.precision
    if width is None:
        try:
            return Nets(VUNet.from_pretrained(precision=precision),
                        GONet.from_pretrained(precision=precision),
                        FloorNet.from_pretrained(precision=precision),
                        {mode: FloorNet.from_pretrained(shipped_weights(FLOOR_WEIGHTS[mode]),
                                                        precision=precision) for mode in MODES},
                        "shipped", runtime)
        except FileNotFoundError:
            pass
    torch.manual_seed(0)
    size = {} if width is None else {"width": width}
    future = FloorNetModel(width or FLOORNET_WIDTH, 128, frames=2, steps=5)
    return Nets(VUNet(**size, precision=precision), GONet(**size, precision=precision),
                FloorNet(**size, precision=precision),
                dict.fromkeys(MODES, FloorNet(future, precision=precision)), "random-init", runtime)


class Entry(NamedTuple):
    """A timed shield: its label in the printout and ``make(env, mode, nets, **shield kwargs)``
    -> the shield."""

    label: str
    make: Callable[..., Any]


def _vunet_shield(estimator: str) -> Callable[..., Any]:
    from vunet_gym.shields import VUNetShield

    return lambda env, mode, nets, **kw: VUNetShield(
        env, mode=mode, vunet=nets.vunet, **{estimator: nets.scorers[estimator]}, **kw)


def _floor_shield(env, mode: str, nets: Nets, **kw: Any) -> Any:
    from vunet_gym.shields import FloorShield

    return FloorShield(env, mode=mode, floornet=nets.futures[mode], **kw)


SHIELDS: dict[str, Entry] = {"": Entry("GONet", _vunet_shield("gonet")),
                             "floornet_": Entry("FloorNet", _vunet_shield("floornet")),
                             "floor_": Entry("floor", _floor_shield)}
"""The timed shields by key prefix: add an entry to time another shield path."""
ROWS = (("multipath_ms", "multi-path, every row (8 x 4 steps)"),
        ("multipath_safe_ms", "multi-path, lazy, safe proposal"),
        ("multipath_lazy_ms", "multi-path, lazy, all frames"),
        ("early_warning_ms", "early warning (1 row x 4 steps)"))
"""The printed figures of each entry: key suffix, label."""


def _frames(count: int, seed: int) -> tuple[list[dict[str, np.ndarray]], list[np.ndarray]]:
    """``count`` observations and the careful driver's proposals in a held-out Crossing scene."""
    from vunet_gym.envs.drivers import Driver
    from vunet_gym.envs.world_env import CrossingEnv

    test = split_buildings("test")
    env = CrossingEnv(buildings=test[:1])
    driver = Driver("careful", seed=seed)
    obs_list, actions = [], []
    try:
        obs, _ = env.reset(seed=seed)
        while len(obs_list) < count:
            action = driver(env)
            obs_list.append(obs)
            actions.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset()
    finally:
        env.close()
    return obs_list, actions


@torch.no_grad()
def naive_multipath(model: VUNetModel, gonet: GONetModel, obs: dict[str, np.ndarray],
                    twists: np.ndarray) -> np.ndarray:
    """Probabilities (rows, H + 1) of ``twists`` (rows, H, 2) with no shared work (see module
    docstring); ``model`` and ``gonet`` are float32 eager modules in eval mode."""
    cur, prev = to_model(obs["image"]), to_model(obs["prev_image"])
    measured = torch.as_tensor(obs["twist"], dtype=torch.float32)[None]
    snet, dnet = model.snet, model.dnet
    p_now = float(gonet(cur)[0][0])
    out = np.full((len(twists), twists.shape[1] + 1), p_now)
    for i, seq in enumerate(torch.as_tensor(twists, dtype=torch.float32)):
        xk, xc = prev, cur
        for k in range(len(seq)):
            moved = snet(xk, measured if k == 0 else seq[k - 1:k])
            gencf = snet(xc, seq[k:k + 1])
            pred = gencf if dnet is None else dnet(snet(moved, seq[k:k + 1]), gencf)
            out[i, k + 1] = float(gonet(pred)[0][0])
            xk, xc = xc, pred
    return out


def op_profile(shield: Any, frames: list[tuple[dict, np.ndarray]], top: int = 12) -> list[dict]:
    """The ``top`` ops by self CPU time over one ``shield.assess`` per ``frames`` item
    (observation, proposed action): ``op``, ``ms`` and ``calls`` per decision."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for obs, action in frames:
            shield.assess(action, obs)
    rows = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)[:top]
    n = len(frames)
    return [{"op": e.key, "ms": e.self_cpu_time_total / 1000 / n, "calls": e.count / n}
            for e in rows]


def _timed(shield: Any, frames: list[tuple[dict, np.ndarray]], warm: int
           ) -> tuple[list[float], list[dict]]:
    """Seconds and verdicts of ``shield.assess`` on each of ``frames`` (consecutive) after the
    first ``warm`` (which only warm up); a shield with a near-field memory remembers each frame
    before the next, as it would when driven."""
    times, verdicts = [], []
    for i, (obs, action) in enumerate(frames):
        if i and hasattr(shield, "remember"):
            shield.remember(obs["twist"])
        t0 = time.perf_counter()
        verdict = shield.assess(action, obs)
        if i >= warm:
            times.append(time.perf_counter() - t0)
            verdicts.append(verdict)
    return times, verdicts


def _compare(runs: dict, reference: dict) -> tuple[float, float]:
    """(share of identical decisions, max |p - p_ref| over the entries both scored) of the
    verdicts ``runs`` against ``reference``, both {(prefix, mode): verdicts}."""
    pairs = [(v, r) for key, verdicts in runs.items()
             for v, r in zip(verdicts, reference[key], strict=True)]
    same = sum(all(np.array_equal(v[k], r[k]) for k in DECISION_KEYS) for v, r in pairs)
    diffs = [np.abs(v["probabilities"] - r["probabilities"])[v["scored"] & r["scored"]]
             for v, r in pairs]
    return same / len(pairs), max((float(d.max()) for d in diffs if d.size), default=0.0)


def _ms(times: list[float]) -> float | None:
    """Median milliseconds of ``times`` (s), None if there are none (JSON null)."""
    return 1000 * statistics.median(times) if times else None


def _show(ms: float | None) -> str:
    return "      - ms" if ms is None else f"{ms:7.1f} ms"


def _time_entries(env, nets: Nets, frames: list, warm: int, lazy: bool) -> dict[str, Any]:
    """Eager: ``{prefix}{mode}_ms`` of each ``SHIELDS`` entry and mode on ``frames`` (early
    warning lazily, as it runs by default: its creep row is read only in a hold); lazy:
    multi-path only, ``{prefix}multipath_safe_ms`` (safe proposals) and
    ``{prefix}multipath_lazy_ms`` (all); and the verdicts (key ``verdicts``: {(prefix, mode):
    list})."""
    out: dict[str, Any] = {"verdicts": {}}
    for prefix, entry in SHIELDS.items():
        for mode in MODES[:1] if lazy else MODES:
            shield = entry.make(env, mode, nets, lazy_paths=lazy or mode == "early_warning")
            times, verdicts = _timed(shield, frames, warm)
            out["verdicts"][prefix, mode] = verdicts
            if lazy:
                safe = [t for t, v in zip(times, verdicts, strict=True)
                        if v["source"] == "proposed"]
                out[f"{prefix}multipath_safe_ms"] = _ms(safe)
                out[f"{prefix}multipath_lazy_ms"] = _ms(times)
            else:
                out[f"{prefix}{mode}_ms"] = _ms(times)
    return out


def bench_shield(decisions: int = 30, naive_decisions: int = 10, width: int | None = None,
                 seed: int = 0, profile: int = 0) -> dict:
    """Time VUNetShield decisions (see module docstring).

    Args:
        decisions: frames to time (after 3 warm-up decisions).
        naive_decisions: the first frames of those to time the naive version on (it is slow),
            and to compare ONNX Runtime on.
        width: net width; None = the shipped weights, or the API's default width untrained.
        seed: episode and driver seed for the frames.
        profile: multi-path decisions to profile after the timing (0: none).

    Returns:
        ``{prefix}multipath_ms``, ``{prefix}multipath_safe_ms``, ``{prefix}multipath_lazy_ms``,
        ``{prefix}early_warning_ms`` for each ``SHIELDS`` prefix, ``naive_multipath_ms``
        (medians), ``speedup``, ``agreement``, ``max_prob_diff_fp32``, ``max_prob_diff``,
        ``cpu``, ``isa``, ``runtime``, ``precision``, ``weights``, ``width``, ``bf16``,
        ``threads``, ``decisions``, ``naive_decisions``, ``onnxruntime`` where it is installed
        and not the runtime, and ``profile`` (see :func:`op_profile`) if asked for.
    """
    from vunet_gym.envs.world_env import CrossingEnv

    runtime = rt.choose_runtime()
    nets = _nets(width, runtime)
    warm = 3
    obs_list, actions = _frames(decisions + warm, seed)
    frames = list(zip(obs_list, actions, strict=True))
    naive_decisions = min(naive_decisions, decisions)
    env = CrossingEnv(buildings=[3])
    result: dict = {"cpu": cpu_model(), "isa": cpu_isa(), "runtime": runtime.name,
                    "precision": runtime.precision, "weights": nets.weights,
                    "width": nets.vunet.model.snet.config["width"],
                    "bf16": bf16_supported("cpu"), "threads": torch.get_num_threads(),
                    "decisions": decisions, "naive_decisions": naive_decisions}
    try:
        eager = _time_entries(env, nets, frames, warm, lazy=False)
        lazy = _time_entries(env, nets, frames, warm, lazy=True)
        reference = (eager if runtime == FP32 else
                     _time_entries(env, _nets(width, FP32), frames, warm, lazy=False))
        agreement, diff = _compare(eager["verdicts"] | lazy.pop("verdicts"),
                                   reference["verdicts"])
        result |= {k: v for k, v in eager.items() if k != "verdicts"} | lazy
        result |= {"agreement": agreement, "max_prob_diff_fp32": diff}
        if runtime.name != "onnxruntime" and rt.onnxruntime_available():
            ort = Nets(nets.vunet, nets.gonet, nets.floornet, nets.futures, nets.weights,
                       rt.Runtime("onnxruntime", "fp32"))
            some = frames[:warm + naive_decisions]
            alt = _time_entries(env, ort, some, warm, lazy=False)
            agreement, diff = _compare(alt.pop("verdicts"), {
                key: verdicts[:naive_decisions] for key, verdicts in reference["verdicts"].items()})
            result["onnxruntime"] = alt | {"agreement": agreement, "max_prob_diff_fp32": diff}
        shield = SHIELDS[""].make(env, "multipath", nets, lazy_paths=False)
        if profile:
            result["profile"] = op_profile(shield, frames[warm:warm + profile])
        model, gonet_model = nets.vunet.model.eval(), nets.gonet.model.eval()
        times, diffs = [], []
        for (obs, action), verdict in list(zip(frames[warm:], eager["verdicts"]["", "multipath"],
                                               strict=True))[:naive_decisions]:
            twists = shield.candidates(action)[1]
            t0 = time.perf_counter()
            naive = naive_multipath(model, gonet_model, obs, twists)
            times.append(time.perf_counter() - t0)
            diffs.append(float(np.abs(naive - verdict["probabilities"]).max()))
    finally:
        env.close()
    result["naive_multipath_ms"] = _ms(times)
    for prefix in SHIELDS:
        result[f"{prefix}speedup"] = result["naive_multipath_ms"] / result[f"{prefix}multipath_ms"]
    result["max_prob_diff"] = max(diffs)
    return result


def format_bench_shield(result: dict) -> str:
    """The bench result as a few readable lines."""
    lines = [f"shield decision latency on {result['cpu']} ({result['isa']}), {result['runtime']} "
             f"({result['precision']}), {result['threads']} threads: median of "
             f"{result['decisions']} real frames (width {result['width']}, {result['weights']} "
             f"weights)"]
    for suffix, label in ROWS:
        target = f" (target <= {TARGETS_MS[suffix]:.0f})" if suffix in TARGETS_MS else ""
        figures = "  ".join(f"{entry.label} {_show(result[prefix + suffix])}"
                            for prefix, entry in SHIELDS.items())
        lines.append(f"  {label:38s} {figures}{target}")
    speedups = ", ".join(f"{entry.label} x{result[prefix + 'speedup']:.1f}"
                         for prefix, entry in SHIELDS.items())
    lines.append(f"  {'naive multi-path (fp32, no sharing)':38s} GONet "
                 f"{result['naive_multipath_ms']:7.1f} ms (median of {result['naive_decisions']}; "
                 f"speed-up of the eager multi-path decisions: {speedups})")
    lines.append(f"  decisions identical to fp32 eager: {100 * result['agreement']:.1f} %, max "
                 f"|p - p_fp32| {result['max_prob_diff_fp32']:.2g}; max |p - p_naive| "
                 f"{result['max_prob_diff']:.2g}")
    if "onnxruntime" in result:
        ort = result["onnxruntime"]
        for suffix, label in (("multipath_ms", "multi-path"),
                              ("early_warning_ms", "early warning")):
            figures = "  ".join(f"{entry.label} {_show(ort[prefix + suffix])}"
                                for prefix, entry in SHIELDS.items())
            lines.append(f"  {'ONNX Runtime scoring, ' + label:38s} {figures}")
        lines.append(f"  ONNX Runtime: decisions identical to fp32 eager "
                     f"{100 * ort['agreement']:.1f} %, max |p - p_fp32| "
                     f"{ort['max_prob_diff_fp32']:.2g} ({result['naive_decisions']} frames)")
    if "profile" in result:
        lines.append("  most time in one multi-path decision (self CPU ms, calls):")
        lines += [f"    {r['op']:32s} {r['ms']:6.2f} ms {r['calls']:6.1f}"
                  for r in result["profile"]]
    return "\n".join(lines)
