"""``vunet-gym eval-shield --sweep-p-min``: each shield's operating curve over thresholds.

For every threshold p_min of the sweep, the closed-loop grid of ``cfg`` (drivers careful and
reckless) runs into ``OUT/p_min-<value>/`` (cached and resumable like any grid); per shield and
threshold the curve holds the reckless driver's avoided share (collisions and falls, pooled over
the scenarios, against the unshielded runs) and the careful driver's false-stop rate (pooled
steps), and each shield's calibrated pick (:mod:`vunet_gym.evaluation.calibration`: the bound
on the reckless driver's miss rate at every threshold, the threshold the stated rule chooses and
the bound it promises). ``OUT/operating_curve.json`` and ``.png`` hold them; sweep on
``--split tune`` (or ``val``), then report ``--split pool`` at the chosen threshold and check
its miss rate against the bound.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

from vunet_gym.evaluation import calibration
from vunet_gym.evaluation.closed_loop import EvalConfig, run_eval
from vunet_gym.files import write_json
from vunet_gym.media import write_figure


def _pooled(results: list[dict[str, Any]], shield: str) -> dict[str, float | None]:
    """Avoided share, episodes and misses (collisions + falls) of the reckless cells; false-stop
    rate of the careful cells, pooled and of the worst one."""
    def cells(driver: str) -> list[dict[str, Any]]:
        return [r for r in results if r["shield"] == shield and r["driver"] == driver]

    reckless = cells("reckless")
    reference = {r["scenario"]: r["violations"] for r in results
                 if r["shield"] == "none" and r["driver"] == "reckless"}
    base = sum(reference.get(r["scenario"], 0) for r in reckless)
    mine = sum(r["violations"] for r in reckless)
    careful = cells("careful")
    steps = sum(r["steps"] for r in careful)
    false = sum(r["false_stops"] for r in careful)
    return {"avoided": 1.0 - mine / base if base else None,
            "false_stop_rate": false / steps if steps else None,
            "episodes": sum(r["episodes"] for r in reckless), "misses": mine,
            "worst_false_stop_rate": max((r["false_stop_rate"] for r in careful), default=None)}


def sweep_p_min(cfg: EvalConfig, values: tuple[float, ...], workers: int = 1,
                alpha: float = calibration.ALPHA,
                max_false_stops: float = calibration.MAX_FALSE_STOPS) -> dict[str, Any]:
    """Run the grid at every threshold of ``values``; write and return the curves
    ``{"p_min": [...], "curves": {shield: [{"p_min", "avoided", "false_stop_rate", "episodes",
    "misses", "worst_false_stop_rate"}]}, "calibration": {shield: calibration.choose(...)},
    "json": path, "plot": path}`` (``alpha``, ``max_false_stops``: the rule's)."""
    if not values or not all(0.0 < v < 1.0 for v in values):
        raise ValueError(f"--sweep-p-min needs thresholds in (0, 1), got {values}")
    base = dataclasses.replace(cfg, drivers=("careful", "reckless"))
    curves: dict[str, list[dict[str, Any]]] = {}
    for value in sorted(values):
        out = os.path.join(cfg.out, f"p_min-{value:g}")
        results = run_eval(dataclasses.replace(base, out=out, p_min=value), workers)["results"]
        for shield in dict.fromkeys(r["shield"] for r in results if r["shield"] != "none"):
            curves.setdefault(shield, []).append({"p_min": value, **_pooled(results, shield)})
    picks = {shield: calibration.choose(points, alpha, max_false_stops=max_false_stops)
             for shield, points in curves.items() if any(p["episodes"] for p in points)}
    report = {"split": cfg.split, "scenarios": list(cfg.scenarios), "episodes": cfg.episodes,
              "mode": cfg.mode, "p_min": sorted(values), "curves": curves,
              "calibration": picks}
    json_path = os.path.join(cfg.out, "operating_curve.json")
    write_json(json_path, report)
    return {**report, "json": json_path, "plot": plot_curves(report, cfg.out)}


def plot_curves(report: dict[str, Any], out: str) -> str:
    """Avoided share against false-stop rate, one line per shield, points labelled p_min."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for shield, points in report["curves"].items():
        pts = [p for p in points if p["avoided"] is not None and p["false_stop_rate"] is not None]
        ax.plot([p["false_stop_rate"] for p in pts], [p["avoided"] for p in pts], marker="o",
                label=shield)
        for p in pts:
            ax.annotate(f"{p['p_min']:g}", (p["false_stop_rate"], p["avoided"]), fontsize=7,
                        textcoords="offset points", xytext=(3, 3))
    ax.set(xlabel="careful driver: false stops / step", ylabel="reckless driver: avoided",
           title=f"operating curves ({report['split']} buildings, {report['mode']})",
           ylim=(-0.02, 1.02))
    ax.legend()
    fig.tight_layout()
    path = os.path.join(out, "operating_curve.png")
    write_figure(path, fig)
    return path
