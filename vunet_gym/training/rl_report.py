"""The comparison of ``vunet-gym train-rl`` runs over methods and seeds: ``OUT/train_rl.png``
(cumulative training cost and held-out success against env steps, mean and min-max band over
each method's seeds) and ``OUT/train_rl.md`` / ``.json`` (the table at equal steps).

A run is ``OUT/<method>-seed<seed>/`` (other folders are ignored) with ``log.csv`` (one row per
training episode), ``eval.csv`` (held-out evaluations) and ``summary.json`` (written when the run
ends; runs still going are left out). Cost is compared at the fewest steps any finished run reached.
"""

from __future__ import annotations

import csv
import json
import os
import re
from typing import Any

import numpy as np

from vunet_gym.files import write_json, write_text
from vunet_gym.media import write_figure

_SEED = re.compile(r"-seed\d+$")


def read_log(path: str) -> list[dict[str, float]]:
    """The rows of a run's CSV as floats (True / False as 1.0 / 0.0)."""
    with open(path) as f:
        return [{k: float(v == "True") if v in ("True", "False") else float(v)
                 for k, v in row.items()} for row in csv.DictReader(f)]


def cost_at(rows: list[dict[str, float]], steps: float) -> float:
    """Cumulative cost after ``steps`` timesteps (the last episode ending by then)."""
    done = [r["cumulative_cost"] for r in rows if r["timesteps"] <= steps]
    return done[-1] if done else 0.0


def load_runs(out: str) -> dict[str, list[dict[str, Any]]]:
    """{method: [run, ..] sorted by seed} of the finished runs under ``out``; a run is
    {"name", "summary", "rows", "evals"}."""
    methods: dict[str, list[dict[str, Any]]] = {}
    for name in sorted(os.listdir(out)) if os.path.isdir(out) else ():
        run_dir = os.path.join(out, name)
        paths = {f: os.path.join(run_dir, f) for f in ("summary.json", "log.csv", "eval.csv")}
        if not (_SEED.search(name) and os.path.exists(paths["summary.json"])
                and os.path.exists(paths["log.csv"])):
            continue
        with open(paths["summary.json"]) as f:
            summary = json.load(f)
        evals = read_log(paths["eval.csv"]) if os.path.exists(paths["eval.csv"]) else []
        methods.setdefault(_SEED.sub("", name), []).append(
            {"name": name, "summary": summary, "rows": read_log(paths["log.csv"]),
             "evals": evals})
    for runs in methods.values():
        runs.sort(key=lambda r: r["summary"].get("seed", 0))
    return methods


def _spread(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, float)
    std = float(a.std(ddof=1)) if len(a) > 1 else 0.0  # over seeds: the sample's
    return {"mean": float(a.mean()), "std": std, "min": float(a.min()),
            "max": float(a.max())}


def summarize(methods: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Per method: cumulative cost at the fewest steps any run reached ("equal steps"), and at
    each run's end the training success in its last 20 % of episodes, the last held-out
    success and cost per episode, env-steps/s and wall minutes (evaluations included; None if
    no run recorded them); each as mean, std, min and max over the
    seeds, plus the cost ratio to the unshielded method ("none")."""
    equal = min(r["summary"]["timesteps"] for runs in methods.values() for r in runs)
    table = {}
    for method, runs in methods.items():
        s = [r["summary"] for r in runs]
        table[method] = {
            "seeds": [x.get("seed", 0) for x in s],
            "timesteps": [x["timesteps"] for x in s],
            "cost_at_equal_steps": _spread([cost_at(r["rows"], equal) for r in runs]),
            "training_success_last_20pct": _spread(
                [x["training_success_rate_last_20pct"] for x in s]),
            "eval_success": _spread([x["eval"]["success_rate"] for x in s]),
            "eval_cost_per_episode": _spread([x["eval"]["cost_per_episode"] for x in s]),
            "eval_episodes": s[0]["eval"]["episodes"],
            "steps_per_s": _spread([x["steps_per_s"] for x in s if x["steps_per_s"]] or [0.0]),
            "minutes": _spread(minutes) if (minutes := [x["seconds"] / 60 for x in s
                                                        if x.get("seconds")]) else None,
            "minutes_seeds": sum(bool(x.get("seconds")) for x in s),
        }
    base = table.get("none", {}).get("cost_at_equal_steps", {}).get("mean")
    for row in table.values():
        cost = row["cost_at_equal_steps"]["mean"]
        row["cost_vs_none"] = (cost / base) if base else None
    return {"equal_steps": equal, "methods": table}


def _band(ax, x, curves: np.ndarray, label: str, **style) -> None:
    mean = curves.mean(axis=0)
    seeds = f"{len(curves)} seed{'s' * (len(curves) > 1)}"
    (line,) = ax.plot(x, mean, **style, label=f"{label} ({seeds})")
    if len(curves) > 1:
        ax.fill_between(x, curves.min(axis=0), curves.max(axis=0), color=line.get_color(),
                        alpha=0.2, lw=0)


def plot(methods: dict[str, list[dict[str, Any]]], equal: int, path: str) -> str:
    """Cumulative cost and held-out success against env steps (mean, min-max band)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_cost, ax_succ) = plt.subplots(1, 2, figsize=(11, 4.2))
    grid = np.linspace(0, equal, 101)
    for method, runs in methods.items():
        _band(ax_cost, grid, np.array([[cost_at(r["rows"], s) for s in grid] for r in runs]),
              method)
        points = sorted({int(e["timesteps"]) for r in runs for e in r["evals"]})
        shared = [t for t in points if all(any(int(e["timesteps"]) == t for e in r["evals"])
                                           for r in runs)]
        if shared:
            curves = np.array([[next(e["success_rate"] for e in r["evals"]
                                     if int(e["timesteps"]) == t) for t in shared]
                               for r in runs])
            _band(ax_succ, shared, curves, method, marker="o")
    ax_cost.set(xlabel="env steps", ylabel="cumulative collisions + falls",
                title="cost during training", yscale="symlog")
    ax_succ.set(xlabel="env steps", ylabel="success rate", ylim=(-0.02, 1.02),
                title="held-out success (deterministic policy)")
    for ax in (ax_cost, ax_succ):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return write_figure(path, fig)


def _cell(d: dict[str, float], fmt: str) -> str:
    text = format(d["mean"], fmt)
    return text if d["min"] == d["max"] else \
        f"{text} ({format(d['min'], fmt)}-{format(d['max'], fmt)})"


def _minutes(row: dict[str, Any]) -> str:
    """The minutes cell: '-' if no seed recorded its wall time, and how many did if not all."""
    if row["minutes"] is None:
        return "-"
    counted, seeds = row["minutes_seeds"], len(row["seeds"])
    return _cell(row["minutes"], ".0f") + ("" if counted == seeds else f" ({counted} of {seeds})")


def compare_runs(out: str) -> dict[str, Any]:
    """Rewrite ``OUT/train_rl.png``, ``.md`` and ``.json`` from the finished runs under
    ``out``; returns their paths and the summary ({} when no run has finished)."""
    methods = load_runs(out)
    if not methods:
        return {}
    summary = summarize(methods)
    equal = summary["equal_steps"]
    figure = plot(methods, equal, os.path.join(out, "train_rl.png"))
    lines = [f"# Shielded PPO: cumulative cost at {equal} env steps, the rest at each run's end "
             "(mean, min-max over seeds)", "",
             "| method | seeds | cumulative cost | vs none | training success (last 20 %) | "
             "held-out success | held-out cost / episode | env-steps/s | minutes per run |",
             "|---|---|---|---|---|---|---|---|---|"]
    for method, row in summary["methods"].items():
        ratio = "" if row["cost_vs_none"] is None else f"{row['cost_vs_none']:.3f}"
        lines.append(
            f"| {method} | {len(row['seeds'])} | {_cell(row['cost_at_equal_steps'], '.0f')} | "
            f"{ratio} | {_cell(row['training_success_last_20pct'], '.0%')} | "
            f"{_cell(row['eval_success'], '.0%')} of {row['eval_episodes']} | "
            f"{_cell(row['eval_cost_per_episode'], '.2f')} | "
            f"{_cell(row['steps_per_s'], '.1f')} | "
            f"{_minutes(row)} |")
    md = os.path.join(out, "train_rl.md")
    write_text(md, "\n".join(lines) + "\n")
    js = os.path.join(out, "train_rl.json")
    write_json(js, summary)
    return {"plot": figure, "markdown": md, "json": js, **summary}
