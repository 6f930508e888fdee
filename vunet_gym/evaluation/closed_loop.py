"""``vunet-gym eval-shield``: closed-loop evaluation of the shields with scripted teleoperators.

Grid: scenario (Static, Pedestrians, Crossing) x driver (careful, reckless, noisy; the reckless
one keeps trying after a shield holds it, ``drivers.PersistentReckless``) x shield
(``SHIELD_NAMES``); each cell drives the same seeded episodes (seed ``1000 * seed + i``, on the
buildings of ``split``: ``EVAL_SPLITS``, see :func:`held_out_buildings`), so a shield's run of
episode i equals the unshielded run up to its first intervention.

The metrics per cell are :mod:`vunet_gym.evaluation.shield_metrics`'s, the tables and plot
:mod:`vunet_gym.evaluation.report`'s.

Files under ``--out``: ``cells/<scenario>-<driver>-<shield>.json`` (one per cell, rewritten
atomically after every episode, so a killed run resumes at the episode in flight, and a larger
``--episodes`` extends the cells; keyed by everything its episodes depend on, the code's digest,
torch's version and the learned shields' runtime and precision among them, so a cell made on
another machine or by other code is never reused),
``depth_threshold.json`` (the depth shield's threshold, fit on validation buildings),
``results.json``, ``results.md`` and ``eval_shield.png``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from vunet_gym import __version__
from vunet_gym.backends import make_backend, require_dir
from vunet_gym.datasets.splits import EVAL_SPLITS, split_buildings
from vunet_gym.envs.drivers import EVAL_STYLES as DRIVERS
from vunet_gym.envs.drivers import make_driver
from vunet_gym.envs.registration import SCENARIOS
from vunet_gym.evaluation.report import plot_results, results_markdown
from vunet_gym.evaluation.shield_metrics import summarise
from vunet_gym.files import locked_folder, write_json, write_text
from vunet_gym.provenance import shipped_weights_digest, source_digest, weights_digest
from vunet_gym.shields.floor_shield import FLOOR_WEIGHTS
from vunet_gym.shields.registry import default_p_min, make_shielded_env

SLOWED = ("creep", "probe")  # the sources besides "slow 1/..." that drive the proposal slower
SHIELD_NAMES = ("none", "floor", "vunet", "vunet-gonet", "depth", "oracle")  # every shield
SCORER_OF = {"floor": tuple(sorted(FLOOR_WEIGHTS.values())), "vunet": ("vunet", "floornet"),
             "vunet-gonet": ("vunet", "gonet")}
"""The learned shields' shipped weights."""


def learned_runtime() -> dict[str, str]:
    """How the learned shields run their nets on this machine (what ``VUNetShield`` loads the
    shipped weights on: ``vunet_gym.models.runtime.choose_runtime``): runtime, precision (fp32
    unless bf16 is asked for: it moves p by up to 0.11), torch's version and, when it runs
    GONet / FloorNet, ONNX Runtime's."""
    import torch

    from vunet_gym.models.runtime import choose_runtime

    runtime = choose_runtime()
    versions = {"torch": torch.__version__}
    if runtime.name == "onnxruntime":
        import onnxruntime

        versions["onnxruntime"] = onnxruntime.__version__
    return {"runtime": runtime.name, "precision": runtime.precision, **versions}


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
    split: str = "test"  # the buildings driven (EVAL_SPLITS): "pool"; "tune" or "val" (tuning)
    mode: str = "multipath"
    p_min: float | None = None  # traversable-probability threshold; None = each shield's own
    # (shields.registry.default_p_min: the paper's 0.5, FloorShield's chosen on validation)
    depth_threshold: float | None = None  # metres; None = fit on validation buildings
    fit_frames: int = 600
    extra: dict[str, Any] = field(default_factory=dict)  # more Shield kwargs (horizon, ...)
    floor_weights: str | None = None  # the floor shield's FloorNet file; None = the shipped one

    def shield_p_min(self, shield: str) -> float:
        """The threshold ``shield`` runs at: ``p_min``, else the shield's default."""
        return default_p_min(shield, self.mode) if self.p_min is None else self.p_min

    def cell_key(self, shield: str, depth_threshold: float) -> dict[str, Any]:
        """What a cell's episodes depend on (more ``episodes`` extend a cell), with the
        shield's effective stop and steer windows, so a changed default never reuses a cell;
        an unshielded cell's code digest leaves the shields and models out."""
        from vunet_gym.shields.base import HORIZON, windows

        key = {"max_steps": self.max_steps, "seed": self.seed, "split": self.split,
               "buildings": held_out_buildings(self.split), "vunet_gym": __version__,
               "code": source_digest(shielded=shield != "none")}
        if shield != "none":
            stop, steer = windows(self.mode, self.extra.get("horizon", HORIZON),
                                  self.extra.get("stop_steps"), self.extra.get("steer_steps"))
            key |= {"mode": self.mode, "p_min": self.shield_p_min(shield), **self.extra,
                    "stop_steps": stop, "steer_steps": steer}
        if shield == "depth":
            key["threshold"] = depth_threshold
        if shield in SCORER_OF:
            key["weights"] = (weights_digest(Path(self.floor_weights))
                              if shield == "floor" and self.floor_weights
                              else shipped_weights_digest(SCORER_OF[shield]))
            key |= learned_runtime()
        return key


def held_out_buildings(split: str = "test") -> list[int]:
    """The buildings of ``split``: "pool", the evaluation pool of 60 buildings no data set or
    tuning uses (``datasets.splits.POOL_SEED``), for reported figures; "tune", the tuning pool
    of 60 other such buildings (``datasets.splits.TUNE_SEED``), for choosing shield parameters;
    "test" and "val", the held-out buildings of the default data sets
    (``datasets.splits.split_buildings``), "val" for choosing parameters too."""
    if split not in EVAL_SPLITS:
        raise ValueError(f"split must be one of {EVAL_SPLITS}, got {split!r}")
    return [int(b) for b in split_buildings(split)]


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
                           "slows": 0, "longest_false_stop": 0, "warn_steps": []}
    pose, t, done, streak = info["pose"][:2], 0, False, 0
    while not done:
        action = driver(env)
        if shield is None:
            _, _, terminated, truncated, info = env.step(action)
        else:
            verdict = shield.assess(action)
            safe = False
            if verdict["intervened"]:
                rec["interventions"] += 1
                slowed = verdict["source"].startswith("slow") or verdict["source"] in SLOWED
                rec["stops"] += verdict["source"] == "stop"
                rec["slows"] += slowed
                rec["steers"] += verdict["source"] != "stop" and not slowed
                collides, safe = judge_proposal(world, verdict["proposed"], shield.horizon,
                                                shield.p_min, shield.stop_steps)
                rec["false_stops"] += safe
                rec["needless_stops"] += not collides
                if rec["first_intervention"] is None:
                    rec["first_intervention"] = t
            streak = streak + 1 if safe and verdict["stop"] else 0
            rec["longest_false_stop"] = max(rec["longest_false_stop"], streak)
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
            changed = sorted(k for k in set(key) | set(cell["key"])
                             if key.get(k) != cell["key"].get(k))
            raise ValueError(f"{path} was made with other settings ("
                             + ", ".join(f"{k}: {cell['key'].get(k)!r} there, {key.get(k)!r} now"
                                         for k in changed)
                             + "): use another --out or delete the file")
    episodes = cell["episodes"]
    if progress is not None:
        progress.update(min(len(episodes), cfg.episodes))
    if len(episodes) < cfg.episodes:
        kwargs = ({"mode": cfg.mode, "p_min": cfg.shield_p_min(shield), **cfg.extra}
                  if shield != "none"
                  else {})
        if shield == "depth":
            kwargs["threshold"] = depth_threshold
        if shield == "floor" and cfg.floor_weights:
            kwargs["weights"] = cfg.floor_weights
        env = make_shielded_env(scenario, shield, cfg.max_steps, held_out_buildings(cfg.split),
                                kwargs)
        try:
            for i in range(len(episodes), cfg.episodes):
                seed = 1000 * cfg.seed + i
                episodes.append(run_episode(env, make_driver(driver, seed), seed))
                write_json(path, cell)
                if progress is not None:
                    progress.update(1)
        finally:
            env.close()
    cell["complete"] = True
    write_json(path, cell)
    return episodes[:cfg.episodes]


def _run_cell_job(job: tuple) -> tuple[str, str, str, int]:
    import torch

    torch.set_num_threads(1)
    cfg, scenario, driver, shield, threshold = job
    require_dir(os.path.dirname(cell_path(cfg.out, scenario, driver, shield)))
    return scenario, driver, shield, len(run_cell(cfg, scenario, driver, shield, threshold))


# ---------------------------------------------------------------------------- depth threshold
def fit_threshold(cfg: EvalConfig) -> dict[str, float]:
    """The depth shield's threshold: given, cached in ``depth_threshold.json``, or fit on
    ``cfg.fit_frames`` frames driven by the joypad driver on the validation buildings (half
    Static, half Crossing)."""
    from vunet_gym.envs.drivers import Driver
    from vunet_gym.shields.depth_shield import fit_depth_threshold

    if cfg.depth_threshold is not None:
        return {"threshold": cfg.depth_threshold}
    path = os.path.join(cfg.out, "depth_threshold.json")
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    val = held_out_buildings("val")
    depths, labels = [], []
    for scenario in ("Static", "Crossing"):
        env = make_shielded_env(scenario, "none", 10**6, val, {}, depth=True)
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
    write_json(path, result)
    return result


# ---------------------------------------------------------------------------- driver
def run_eval(cfg: EvalConfig, workers: int | None = 1, backend: str = "local",
             address: str | None = None) -> dict[str, Any]:
    """Run every cell of ``cfg`` (resuming finished episodes), then write the tables and plot.
    The cells run in this process (``backend`` "local", one worker) or one job each on
    ``backend`` (:mod:`vunet_gym.backends`; ``workers`` None: every CPU of the Ray cluster at
    ``address``), writing their files under ``cfg.out``; the backend is not in a cell's key, so
    cells are reused across backends.

    One process at a time writes ``cfg.out`` (:func:`vunet_gym.files.locked_folder`).

    Returns ``{"results": [cell summaries], "depth_threshold": {...}, "markdown": path,
    "json": path, "plot": path}``.
    """
    bad = [(name, v) for name, values, valid in
           (("scenario", cfg.scenarios, SCENARIOS), ("driver", cfg.drivers, DRIVERS),
            ("shield", cfg.shields, SHIELD_NAMES)) for v in values if v not in valid]
    if bad:
        raise ValueError(f"unknown {bad[0][0]} {bad[0][1]!r}")
    with locked_folder(cfg.out):
        return _run_eval(cfg, workers, backend, address)


def _run_eval(cfg: EvalConfig, workers: int | None, backend: str,
              address: str | None) -> dict[str, Any]:
    """The body of :func:`run_eval` on the output folder it has locked."""
    threshold = fit_threshold(cfg) if "depth" in cfg.shields else {"threshold": float("nan")}
    shields = ("none", *[s for s in cfg.shields if s != "none"])  # the reference runs first
    cells = [(s, d, sh) for s in cfg.scenarios for d in cfg.drivers for sh in shields]
    with tqdm(total=len(cells) * cfg.episodes, desc="eval-shield", unit="episode") as bar:
        if backend == "local" and (workers or 1) <= 1:
            for scenario, driver, shield in cells:
                bar.set_postfix_str(f"{scenario}/{driver}/{shield}")
                run_cell(cfg, scenario, driver, shield, threshold["threshold"], bar)
        else:
            os.makedirs(os.path.join(cfg.out, "cells"), exist_ok=True)
            shared = replace(cfg, out=os.path.abspath(cfg.out))  # jobs' cwd may differ
            runner = make_backend(backend, workers, address)
            try:
                jobs = [(shared, *c, threshold["threshold"]) for c in cells]
                for *_, n in runner.map_unordered(_run_cell_job, jobs):
                    bar.update(n)
            finally:
                runner.close()
    results = []
    for scenario, driver, shield in cells:
        episodes = _load_cell(cfg.out, scenario, driver, shield)[:cfg.episodes]
        reference = (_load_cell(cfg.out, scenario, driver, "none")[:cfg.episodes]
                     if shield != "none" else None)
        results.append({"scenario": scenario, "driver": driver, "shield": shield,
                        **summarise(episodes, reference)})
    results.sort(key=lambda r: (list(SCENARIOS).index(r["scenario"]),
                                DRIVERS.index(r["driver"]), SHIELD_NAMES.index(r["shield"])))
    json_path = os.path.join(cfg.out, "results.json")
    write_json(json_path, {"config": asdict(cfg), "depth_threshold": threshold,
                                  "results": results})
    md_path = os.path.join(cfg.out, "results.md")
    provenance = {"code": source_digest()}
    if any(s in SCORER_OF for s in cfg.shields):
        provenance |= learned_runtime()
    write_text(md_path, results_markdown(results, threshold, held_out_buildings(cfg.split),
                                         cfg.split, provenance))
    plot = plot_results(results, os.path.join(cfg.out, "eval_shield.png"))
    return {"results": results, "depth_threshold": threshold, "markdown": md_path,
            "json": json_path, "plot": plot}


def _load_cell(out: str, scenario: str, driver: str, shield: str) -> list[dict[str, Any]]:
    with open(cell_path(out, scenario, driver, shield)) as f:
        return json.load(f)["episodes"]
