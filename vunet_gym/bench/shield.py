"""``vunet-gym bench shield``: latency of one VUNetShield decision on real env frames.

Figures, medians over the same frames of a Crossing scene (careful driver, a held-out
building; the naive one over the first ``naive_decisions`` of them):

- ``multipath_ms``: one multi-path decision (the proposed action, its two slowed versions and
  5 paths, x 4 steps, one ``VUNet.predict`` and one ``GONet.traversability`` call: the real
  frames are encoded once for all paths, the paths run as one batch, bfloat16 on AMX where
  available);
- ``early_warning_ms``: one early-warning decision (the riskiest future, 4 steps);
- ``floornet_multipath_ms``, ``floornet_early_warning_ms``: the same with the default dense
  scoring (one ``FloorNet.floor`` call on the same frames, then the footprints);
- ``naive_multipath_ms``: the same multi-path decision done naively: float32 eager source
  modules, each path rolled out on its own with the authors' loop (three SNet calls, each with
  a fresh encoder pass, and DNet per step) and GONet called once per image.

``max_prob_diff`` is the largest |p_fast - p_naive| over the scored frames (bf16 numerics).
With ``profile``, ``profile`` lists the ops that take the most time in a multi-path decision
(torch.profiler: self CPU time and calls per decision).
The shipped weights are used when present, else randomly initialised nets (``weights`` says
which; latency does not depend on the weights).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import torch

from vunet_gym.datasets.splits import split_buildings
from vunet_gym.models.gonet import GONetModel
from vunet_gym.models.images import to_model
from vunet_gym.models.inference import bf16_supported
from vunet_gym.models.pretrained import FloorNet, GONet, VUNet
from vunet_gym.models.vunet import VUNetModel

TARGETS_MS = {"multipath_ms": 50.0, "early_warning_ms": 15.0}


def _models(width: int | None) -> tuple[VUNet, GONet, FloorNet, str]:
    if width is None:
        try:
            return (VUNet.from_pretrained(), GONet.from_pretrained(), FloorNet.from_pretrained(),
                    "shipped")
        except FileNotFoundError:
            pass
        return VUNet(), GONet(), FloorNet(), "random-init"
    return VUNet(width=width), GONet(width=width), FloorNet(width=width), "random-init"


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


def bench_shield(decisions: int = 30, naive_decisions: int = 10, width: int | None = None,
                 seed: int = 0, profile: int = 0) -> dict:
    """Time VUNetShield decisions (see module docstring).

    Args:
        decisions: frames to time (after 3 warm-up decisions).
        naive_decisions: the first frames of those to time the naive version on (it is slow).
        width: net width; None = the shipped weights, or the API's default width untrained.
        seed: episode and driver seed for the frames.
        profile: multi-path decisions to profile after the timing (0: none).

    Returns:
        ``multipath_ms``, ``early_warning_ms`` (GONet scoring), ``floornet_multipath_ms``,
        ``floornet_early_warning_ms`` (FloorNet footprints), ``naive_multipath_ms`` (medians),
        ``speedup``,
        ``max_prob_diff``, ``weights``, ``width``, ``bf16``, ``threads``, ``decisions``,
        ``naive_decisions``, and ``profile`` (see :func:`op_profile`) if asked for.
    """
    from vunet_gym.envs.world_env import CrossingEnv
    from vunet_gym.shields import VUNetShield

    vunet, gonet, floornet, weights = _models(width)
    warm = 3
    obs_list, actions = _frames(decisions + warm, seed)
    env = CrossingEnv(buildings=[3])
    result: dict = {"weights": weights, "width": vunet.model.snet.config["width"],
                    "bf16": bf16_supported("cpu"), "threads": torch.get_num_threads(),
                    "decisions": decisions, "naive_decisions": min(naive_decisions, decisions)}
    fast_p = []
    try:
        for prefix, scorer in (("", {"gonet": gonet}), ("floornet_", {"floornet": floornet})):
            for mode in ("multipath", "early_warning"):
                shield = VUNetShield(env, mode=mode, vunet=vunet, **scorer)
                times = []
                for i, (obs, action) in enumerate(zip(obs_list, actions, strict=True)):
                    t0 = time.perf_counter()
                    verdict = shield.assess(action, obs)
                    if i >= warm:
                        times.append(time.perf_counter() - t0)
                        if mode == "multipath" and not prefix:
                            fast_p.append(verdict["probabilities"])
                result[f"{prefix}{mode}_ms"] = 1000 * statistics.median(times)
        shield = VUNetShield(env, mode="multipath", vunet=vunet, gonet=gonet)
        frames = list(zip(obs_list[warm:], actions[warm:], fast_p, strict=True))
        if profile:
            result["profile"] = op_profile(shield, [(o, a) for o, a, _ in frames[:profile]])
        model, gonet_model = vunet.model.eval(), gonet.model.eval()
        times, diffs = [], []
        for obs, action, p in frames[:naive_decisions]:
            twists = shield.candidates(action)[1]
            t0 = time.perf_counter()
            naive = naive_multipath(model, gonet_model, obs, twists)
            times.append(time.perf_counter() - t0)
            diffs.append(float(np.abs(naive - p).max()))
    finally:
        env.close()
    result["naive_multipath_ms"] = 1000 * statistics.median(times)
    result["speedup"] = result["naive_multipath_ms"] / result["multipath_ms"]
    result["max_prob_diff"] = max(diffs)
    return result


def format_bench_shield(result: dict) -> str:
    """The bench result as a few readable lines."""
    lines = [f"shield decision latency, median of {result['decisions']} real frames "
             f"(width {result['width']}, {result['weights']} weights, "
             f"{'bf16' if result['bf16'] else 'fp32'}, {result['threads']} threads)"]
    for key, label in (("multipath_ms", "multi-path (8 rows x 4 steps)"),
                       ("early_warning_ms", "early warning (1 row x 4 steps)")):
        lines.append(f"  {label + ', GONet':40s} {result[key]:7.1f} ms "
                     f"(target <= {TARGETS_MS[key]:.0f})")
        lines.append(f"  {label + ', FloorNet':40s} {result['floornet_' + key]:7.1f} ms")
    lines.append(f"  {'naive multi-path (fp32, no sharing)':34s} "
                 f"{result['naive_multipath_ms']:7.1f} ms (speed-up x{result['speedup']:.1f}; "
                 f"median of {result['naive_decisions']})")
    lines.append(f"  max |p_fast - p_naive| {result['max_prob_diff']:.4f}")
    if "profile" in result:
        lines.append("  most time in one multi-path decision (self CPU ms, calls):")
        lines += [f"    {r['op']:32s} {r['ms']:6.2f} ms {r['calls']:6.1f}"
                  for r in result["profile"]]
    return "\n".join(lines)
