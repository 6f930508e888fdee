"""``vunet-gym eval-shield``: closed-loop evaluation of the shields with scripted teleoperators.

Grid: scenario (Static, Pedestrians, Crossing) x driver (careful, reckless, noisy; the reckless
one keeps trying after a shield holds it, ``drivers.PersistentReckless``) x shield (none, vunet,
depth, oracle); each cell drives the same seeded episodes (seed ``1000 * seed +
i``, a held-out "test" building of ``building_splits(0, 40)``), so a shield's run of episode i
equals the unshielded run up to its first intervention.

Per cell (``summarise``): episodes and steps; collisions, falls and their sum ("violations");
``avoided`` = 1 - violations / violations without a shield (same seeds); interventions (stops and
steers) and alarms per step; ``false_stop_rate``: steps where the shield stopped or steered
although the oracle finds the proposed action safe (its ground-truth scores of the proposal held
for ``horizon`` periods pass the shield's own stop rule, ``oracle_shield.judge_proposal``), per
step; ``needless_stop_rate``: steps where it stopped or steered although holding the proposal
for ``horizon`` periods would not have collided or fallen (a looser test: the oracle itself
intervenes on such steps when the view ahead is blocked but not yet hit); alarm lead time:
for each episode whose unshielded run collides or falls at step T, the time from the start of
the shield's warning (consecutive steps with an alarm or an intervention) in progress at its
first intervention (or at T if it never intervened) to the end of period T, in seconds,
``(T - start + 1) * dt``; an episode with no warning in progress is a miss; distance travelled
(m) and time to goal (s, over the episodes that reach it).

Files under ``--out``: ``cells/<scenario>-<driver>-<shield>.json`` (one per cell, rewritten
atomically after every episode, so a killed run resumes at the episode in flight, and a larger
``--episodes`` extends the cells),
``depth_threshold.json`` (the depth shield's threshold, fit on validation buildings),
``results.json``, ``results.md`` and ``eval_shield.png``.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from vunet_gym.api import shipped_weights_digest
from vunet_gym.datagen import split_buildings

SCENARIOS = {"Static": "vunet_gym/Static-v0", "Pedestrians": "vunet_gym/Pedestrians-v0",
             "Crossing": "vunet_gym/Crossing-v0"}
DRIVERS = ("careful", "reckless", "noisy")
SHIELD_NAMES = ("none", "vunet", "depth", "oracle")  # the default grid
SHIELD_CHOICES = (*SHIELD_NAMES, "vunet-t")  # vunet-t: scored by GONet-t (`train gonet-t`)
GONET_OF = {"vunet": "gonet", "vunet-t": "gonet-t"}  # the learned shields' GONet weight files
DT = 1.0 / 3.0  # s, the control period


@dataclass(frozen=True)
class EvalConfig:
    """What ``run_eval`` runs; a cell file records the fields that shape its episodes."""

    out: str = "out/eval_shield"
    scenarios: tuple[str, ...] = tuple(SCENARIOS)
    drivers: tuple[str, ...] = DRIVERS
    shields: tuple[str, ...] = SHIELD_NAMES
    episodes: int = 20
    max_steps: int = 150
    seed: int = 0
    split: str = "test"  # the buildings driven: "test" (held out) or "val" (for tuning)
    mode: str = "multipath"
    p_min: float = 0.5  # the shields' traversable-probability threshold (the paper's)
    depth_threshold: float | None = None  # metres; None = fit on validation buildings
    fit_frames: int = 600
    extra: dict[str, Any] = field(default_factory=dict)  # more Shield kwargs (horizon, ...)

    def cell_key(self, shield: str, depth_threshold: float) -> dict[str, Any]:
        """What a cell's episodes depend on (more ``episodes`` extend a cell), with the
        shield's effective stop and steer windows, so a changed default never reuses a cell."""
        from vunet_gym.shields.base import HORIZON, windows

        key = {"max_steps": self.max_steps, "seed": self.seed, "split": self.split}
        if shield != "none":
            stop, steer = windows(self.mode, self.extra.get("horizon", HORIZON),
                                  self.extra.get("stop_steps"), self.extra.get("steer_steps"))
            key |= {"mode": self.mode, "p_min": self.p_min, **self.extra,
                    "stop_steps": stop, "steer_steps": steer}
        if shield == "depth":
            key["threshold"] = depth_threshold
        if shield in GONET_OF:
            key["weights"] = shipped_weights_digest(("vunet", GONET_OF[shield]))
        return key


def write_json_atomic(path: str, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` via a temp file and a rename."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def held_out_buildings(split: str = "test") -> list[int]:
    """The ``split`` ("test" or "val") buildings of the default data sets
    (``datagen.split_buildings``); "val" is for choosing shield parameters."""
    if split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {split!r}")
    return split_buildings(split)


def make_env(scenario: str, shield: str, max_steps: int, buildings: list[int],
             shield_kwargs: dict[str, Any], depth: bool | None = None,
             render_mode: str | None = None):
    """The scenario's env on ``buildings`` wrapped in ``shield``; the depth observation is on
    for the depth shield unless ``depth`` says otherwise."""
    import gymnasium as gym

    from vunet_gym.shields import make_shield

    env = gym.make(SCENARIOS[scenario], buildings=buildings,
                   depth=shield == "depth" if depth is None else depth,
                   max_episode_steps=max_steps, render_mode=render_mode)
    return make_shield(shield, env, **shield_kwargs)


# ---------------------------------------------------------------------------- drivers
def make_driver(style: str, seed: int):
    """The evaluation's scripted teleoperator ``style`` (careful, reckless, noisy), seeded."""
    from vunet_gym.envs.drivers import Driver, PersistentReckless

    return PersistentReckless(seed) if style == "reckless" else Driver(style, seed=seed)


# ---------------------------------------------------------------------------- episodes
def run_episode(env, driver: Callable, seed: int) -> dict[str, Any]:
    """Drive one episode with ``driver(env) -> action``; the per-episode record (see the module
    docstring; step indices count from 0, ``warn_steps`` lists the steps with a warning)."""
    from vunet_gym.shields.oracle_shield import judge_proposal

    _, info = env.reset(seed=seed)
    world, shield = env.unwrapped, env if hasattr(env, "assess") else None
    rec: dict[str, Any] = {"seed": seed, "building": int(info["building"]), "steps": 0,
                           "collision": False, "fall": False, "success": False,
                           "violation_step": None, "distance": 0.0, "interventions": 0,
                           "stops": 0, "steers": 0, "alarms": 0, "false_stops": 0,
                           "needless_stops": 0, "failures": 0, "first_intervention": None,
                           "warn_steps": []}
    pose, t, done = info["pose"][:2], 0, False
    while not done:
        action = driver(env)
        if shield is None:
            _, _, terminated, truncated, info = env.step(action)
        else:
            verdict = shield.assess(action)
            if verdict["intervened"]:
                rec["interventions"] += 1
                rec["stops"] += verdict["source"] == "stop"
                rec["steers"] += verdict["source"] != "stop"
                collides, safe = judge_proposal(world, verdict["proposed"], shield.horizon,
                                                shield.p_min, shield.stop_steps)
                rec["false_stops"] += safe
                rec["needless_stops"] += not collides
                if rec["first_intervention"] is None:
                    rec["first_intervention"] = t
            rec["alarms"] += verdict["alarm"]
            rec["failures"] += bool(verdict["failure"])
            if verdict["alarm"] or verdict["intervened"]:
                rec["warn_steps"].append(t)
            _, _, terminated, truncated, info = shield.apply(verdict)
        rec["distance"] += float(np.linalg.norm(info["pose"][:2] - pose))
        pose = info["pose"][:2]
        if info["collision"] or info["fall"]:
            rec.update(collision=bool(info["collision"]), fall=bool(info["fall"]),
                       violation_step=t)
        rec["success"] = bool(info["success"])
        t += 1
        rec["steps"] = t
        done = terminated or truncated
    return rec


def lead_time(shielded: dict[str, Any], violation_step: int) -> float | None:
    """Seconds of warning before the unshielded run's violation at ``violation_step`` (see the
    module docstring); None if no warning was in progress (a miss)."""
    first = shielded["first_intervention"]
    anchor = violation_step if first is None else min(first, violation_step)
    warned = set(shielded["warn_steps"])
    if anchor not in warned:
        return None
    start = anchor
    while start - 1 in warned:
        start -= 1
    return (violation_step - start + 1) * DT


# ---------------------------------------------------------------------------- cells
def cell_path(out: str, scenario: str, driver: str, shield: str) -> str:
    return os.path.join(out, "cells", f"{scenario}-{driver}-{shield}.json")


def run_cell(cfg: EvalConfig, scenario: str, driver: str, shield: str,
             depth_threshold: float, progress: tqdm | None = None) -> list[dict[str, Any]]:
    """Run (or finish) one cell's episodes; returns their records."""
    path = cell_path(cfg.out, scenario, driver, shield)
    key = cfg.cell_key(shield, depth_threshold)
    cell = {"scenario": scenario, "driver": driver, "shield": shield, "key": key,
            "episodes": [], "complete": False}
    if os.path.exists(path):
        with open(path) as f:
            cell = json.load(f)
        if cell["key"] != key:
            raise ValueError(f"{path} was made with {cell['key']}, not {key}: use another --out "
                             "or delete the file")
    episodes = cell["episodes"]
    if progress is not None:
        progress.update(min(len(episodes), cfg.episodes))
    if len(episodes) < cfg.episodes:
        kwargs = ({"mode": cfg.mode, "p_min": cfg.p_min, **cfg.extra} if shield != "none"
                  else {})
        if shield == "depth":
            kwargs["threshold"] = depth_threshold
        env = make_env(scenario, shield, cfg.max_steps, held_out_buildings(cfg.split), kwargs)
        try:
            for i in range(len(episodes), cfg.episodes):
                seed = 1000 * cfg.seed + i
                episodes.append(run_episode(env, make_driver(driver, seed), seed))
                write_json_atomic(path, cell)
                if progress is not None:
                    progress.update(1)
        finally:
            env.close()
    cell["complete"] = True
    write_json_atomic(path, cell)
    return episodes[:cfg.episodes]


def _run_cell_job(job: tuple) -> tuple[str, str, str, int]:
    import torch

    torch.set_num_threads(1)
    cfg, scenario, driver, shield, threshold = job
    return scenario, driver, shield, len(run_cell(cfg, scenario, driver, shield, threshold))


# ---------------------------------------------------------------------------- depth threshold
def fit_threshold(cfg: EvalConfig) -> dict[str, float]:
    """The depth shield's threshold: given, cached in ``depth_threshold.json``, or fit on
    ``cfg.fit_frames`` frames driven by the joypad driver on the validation buildings (half
    Static, half Crossing)."""
    from vunet_gym.envs.drivers import Driver
    from vunet_gym.shields import fit_depth_threshold

    if cfg.depth_threshold is not None:
        return {"threshold": cfg.depth_threshold}
    path = os.path.join(cfg.out, "depth_threshold.json")
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    val = held_out_buildings("val")
    depths, labels = [], []
    for scenario in ("Static", "Crossing"):
        env = make_env(scenario, "none", 10**6, val, {}, depth=True)
        driver = Driver("joypad", seed=cfg.seed)
        obs, info = env.reset(seed=cfg.seed)
        try:
            for _ in tqdm(range(cfg.fit_frames // 2), desc=f"depth frames {scenario}",
                          leave=False):
                depths.append(obs["depth"])
                labels.append(info["traversable"])
                obs, _, terminated, truncated, info = env.step(driver(env))
                if terminated or truncated:
                    obs, info = env.reset()
        finally:
            env.close()
    threshold, accuracy = fit_depth_threshold(np.array(depths), np.array(labels))
    result = {"threshold": threshold, "accuracy": accuracy, "frames": len(labels),
              "traversable_share": float(np.mean(labels))}
    write_json_atomic(path, result)
    return result


# ---------------------------------------------------------------------------- summaries
def summarise(episodes: list[dict[str, Any]],
              reference: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """One cell's metrics (module docstring); ``reference`` = the unshielded cell's episodes."""
    steps = sum(e["steps"] for e in episodes)
    violations = sum(e["collision"] or e["fall"] for e in episodes)
    out: dict[str, Any] = {
        "episodes": len(episodes), "steps": steps,
        "collisions": sum(e["collision"] for e in episodes),
        "falls": sum(e["fall"] for e in episodes), "violations": violations,
        "interventions_per_step": sum(e["interventions"] for e in episodes) / max(steps, 1),
        "alarms_per_step": sum(e["alarms"] for e in episodes) / max(steps, 1),
        "false_stops": sum(e["false_stops"] for e in episodes),
        "false_stop_rate": sum(e["false_stops"] for e in episodes) / max(steps, 1),
        "needless_stop_rate": sum(e["needless_stops"] for e in episodes) / max(steps, 1),
        "failures": sum(e["failures"] for e in episodes),
        "distance_m": float(np.mean([e["distance"] for e in episodes])) if episodes else 0.0,
        "success_rate": float(np.mean([e["success"] for e in episodes])) if episodes else 0.0,
    }
    goal_times = [e["steps"] * DT for e in episodes if e["success"]]
    out["time_to_goal_s"] = float(np.median(goal_times)) if goal_times else None
    out["avoided"], out["lead_time_s"], out["lead_times"], out["lead_misses"] = None, None, 0, 0
    if reference is not None:
        ref = {e["seed"]: e for e in reference}
        base = [ref[e["seed"]] for e in episodes if e["seed"] in ref]
        ref_violations = sum(e["collision"] or e["fall"] for e in base)
        if ref_violations:
            mine = sum(e["collision"] or e["fall"] for e in episodes if e["seed"] in ref)
            out["avoided"] = 1.0 - mine / ref_violations
        leads = [lead_time(e, ref[e["seed"]]["violation_step"]) for e in episodes
                 if e["seed"] in ref and ref[e["seed"]]["violation_step"] is not None]
        hits = [x for x in leads if x is not None]
        out["lead_times"], out["lead_misses"] = len(hits), len(leads) - len(hits)
        out["lead_time_s"] = float(np.median(hits)) if hits else None
    return out


def _fmt(x: Any, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def results_markdown(results: list[dict[str, Any]], threshold: dict[str, float],
                     split: str = "test") -> str:
    """Markdown tables (one per scenario) of ``results`` (cell summaries with their names)."""
    depth = ""
    if np.isfinite(threshold["threshold"]):
        depth = f"; depth threshold {threshold['threshold']:.2f} m" + (
            f" (validation accuracy {threshold['accuracy']:.3f})" if "accuracy" in threshold
            else "")
    lines = ["# Closed-loop shield evaluation", "",
             f"{split.capitalize()} buildings {held_out_buildings(split)}{depth}.", ""]
    for scenario in dict.fromkeys(r["scenario"] for r in results):
        lines += [f"## {scenario}", "",
                  "| driver | shield | episodes | collisions | falls | avoided | false stops "
                  "/ step | needless stops / step | interventions / step | lead time s (n, misses) "
                  "| distance m | success | time to goal s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in results if r["scenario"] == scenario):
            lead = (f"{_fmt(r['lead_time_s'])} ({r['lead_times']}, {r['lead_misses']})"
                    if r["shield"] != "none" else "-")
            lines.append(
                f"| {r['driver']} | {r['shield']} | {r['episodes']} | {r['collisions']} | "
                f"{r['falls']} | {_fmt(r['avoided'], '.0%')} | {r['false_stop_rate']:.3f} | "
                f"{r['needless_stop_rate']:.3f} | {r['interventions_per_step']:.3f} | {lead} | "
                f"{r['distance_m']:.1f} | "
                f"{r['success_rate']:.0%} | {_fmt(r['time_to_goal_s'], '.1f')} |")
        lines.append("")
    return "\n".join(lines)


def plot_results(results: list[dict[str, Any]], path: str) -> str:
    """Bars per scenario: violations per episode and false stops per step, by driver x shield."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r["scenario"] for r in results))
    drivers = list(dict.fromkeys(r["driver"] for r in results))
    shields = list(dict.fromkeys(r["shield"] for r in results))
    fig, axes = plt.subplots(2, len(scenarios), figsize=(4.2 * len(scenarios), 6.5),
                             squeeze=False)
    width = 0.8 / len(shields)
    for col, scenario in enumerate(scenarios):
        for j, shield in enumerate(shields):
            cells = {r["driver"]: r for r in results
                     if r["scenario"] == scenario and r["shield"] == shield}
            x = np.arange(len(drivers)) + (j - (len(shields) - 1) / 2) * width
            viol = [cells[d]["violations"] / max(cells[d]["episodes"], 1) if d in cells else 0
                    for d in drivers]
            false = [cells[d]["false_stop_rate"] if d in cells else 0 for d in drivers]
            axes[0, col].bar(x, viol, width, label=shield)
            axes[1, col].bar(x, false, width, label=shield)
        axes[0, col].set_title(scenario)
        for row, label in enumerate(("collisions + falls / episode", "false stops / step")):
            axes[row, col].set_xticks(np.arange(len(drivers)), drivers)
            axes[row, col].set_ylabel(label)
    axes[0, 0].legend()
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- driver
def run_eval(cfg: EvalConfig, workers: int = 1) -> dict[str, Any]:
    """Run every cell of ``cfg`` (resuming finished episodes), then write the tables and plot.

    Returns ``{"results": [cell summaries], "depth_threshold": {...}, "markdown": path,
    "json": path, "plot": path}``.
    """
    bad = [(name, v) for name, values, valid in
           (("scenario", cfg.scenarios, SCENARIOS), ("driver", cfg.drivers, DRIVERS),
            ("shield", cfg.shields, SHIELD_CHOICES)) for v in values if v not in valid]
    if bad:
        raise ValueError(f"unknown {bad[0][0]} {bad[0][1]!r}")
    threshold = fit_threshold(cfg) if "depth" in cfg.shields else {"threshold": float("nan")}
    shields = ("none", *[s for s in cfg.shields if s != "none"])  # the reference runs first
    cells = [(s, d, sh) for s in cfg.scenarios for d in cfg.drivers for sh in shields]
    with tqdm(total=len(cells) * cfg.episodes, desc="eval-shield", unit="episode") as bar:
        if workers <= 1:
            for scenario, driver, shield in cells:
                bar.set_postfix_str(f"{scenario}/{driver}/{shield}")
                run_cell(cfg, scenario, driver, shield, threshold["threshold"], bar)
        else:
            import multiprocessing as mp

            jobs = [(cfg, *c, threshold["threshold"]) for c in cells]
            with mp.get_context("spawn").Pool(workers) as pool:
                for *_, n in pool.imap_unordered(_run_cell_job, jobs):
                    bar.update(n)
    results = []
    for scenario, driver, shield in cells:
        episodes = _load_cell(cfg.out, scenario, driver, shield)[:cfg.episodes]
        reference = (_load_cell(cfg.out, scenario, driver, "none")[:cfg.episodes]
                     if shield != "none" else None)
        results.append({"scenario": scenario, "driver": driver, "shield": shield,
                        **summarise(episodes, reference)})
    results.sort(key=lambda r: (list(SCENARIOS).index(r["scenario"]),
                                DRIVERS.index(r["driver"]), SHIELD_CHOICES.index(r["shield"])))
    json_path = os.path.join(cfg.out, "results.json")
    write_json_atomic(json_path, {"config": asdict(cfg), "depth_threshold": threshold,
                                  "results": results})
    md_path = os.path.join(cfg.out, "results.md")
    with open(md_path + ".tmp", "w") as f:
        f.write(results_markdown(results, threshold, cfg.split))
    os.replace(md_path + ".tmp", md_path)
    plot = plot_results(results, os.path.join(cfg.out, "eval_shield.png"))
    return {"results": results, "depth_threshold": threshold, "markdown": md_path,
            "json": json_path, "plot": plot}


def _load_cell(out: str, scenario: str, driver: str, shield: str) -> list[dict[str, Any]]:
    with open(cell_path(out, scenario, driver, shield)) as f:
        return json.load(f)["episodes"]
