"""Markdown tables and bar plots of the closed-loop shield evaluation's cell summaries."""

from __future__ import annotations

from typing import Any

import numpy as np

from vunet_gym.media import write_figure


def _fmt(x: Any, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def with_ci(x: float | None, ci: tuple[float, float] | None, spec: str = ".0%") -> str:
    """``x`` with its 95 % interval, e.g. "95% [76%, 99%]"; "-" for no value."""
    if x is None:
        return "-"
    return format(x, spec) + ("" if ci is None else f" [{ci[0]:{spec}}, {ci[1]:{spec}}]")


def worst_building(r: dict[str, Any]) -> str:
    """The building that weighs most in a cell: the most collisions + falls, else the most
    false stops per step, with its share of the cell's episodes; "-" if none stands out."""
    buildings = r.get("buildings") or {}
    if not buildings:
        return "-"
    key = ("violations" if r["violations"] else "false_stop_rate")
    b, worst = max(buildings.items(), key=lambda kv: kv[1][key])
    if not worst[key]:
        return "-"
    value = (f"{worst['violations']} hit" if key == "violations"
             else f"{worst['false_stop_rate']:.1%}")
    return f"{b}: {value} in {worst['episodes']} of {r['episodes']}"


def results_markdown(results: list[dict[str, Any]], threshold: dict[str, float],
                     buildings: list[int], split: str = "test",
                     provenance: dict[str, Any] | None = None) -> str:
    """Markdown tables (one per scenario) of ``results`` (cell summaries with their names) driven
    on the ``split`` ``buildings``; ``provenance`` (runtime, precision, torch, code) is printed
    under the title, so tables from different machines are not mixed up. Rates carry their 95 %
    intervals (:mod:`vunet_gym.evaluation.shield_metrics`); "worst building" names the building
    with the most collisions + falls (else false stops per step) and its episodes."""
    depth = ""
    if np.isfinite(threshold["threshold"]):
        depth = f"; depth threshold {threshold['threshold']:.2f} m" + (
            f" (validation accuracy {threshold['accuracy']:.3f})" if "accuracy" in threshold
            else "")
    lines = ["# Closed-loop shield evaluation", "",
             f"{split.capitalize()} buildings {buildings}{depth}.", ""]
    if provenance:
        lines += ["Ran with " + ", ".join(f"{k} {v}" for k, v in provenance.items()) + ".", ""]
    for scenario in dict.fromkeys(r["scenario"] for r in results):
        lines += [f"## {scenario}", "",
                  "| driver | shield | episodes | buildings | collisions | falls | avoided "
                  "| false stops / step | longest false stop s | needless stops / step "
                  "| interventions / step | slowed / step | lead time s (n, misses) "
                  "| distance m | success | time to goal s | failures | worst building |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in results if r["scenario"] == scenario):
            lead = (f"{_fmt(r['lead_time_s'])} ({r['lead_times']}, {r['lead_misses']})"
                    if r["shield"] != "none" else "-")
            lines.append(
                f"| {r['driver']} | {r['shield']} | {r['episodes']} | "
                f"{len(r.get('buildings') or {})} | {r['collisions']} | {r['falls']} | "
                f"{with_ci(r['avoided'], r.get('avoided_ci'))} | "
                f"{with_ci(r['false_stop_rate'], r.get('false_stop_ci'), '.1%')} | "
                f"{r['longest_false_stop_s']:.1f} | {r['needless_stop_rate']:.3f} | "
                f"{r['interventions_per_step']:.3f} | {r['slows_per_step']:.3f} | {lead} | "
                f"{r['distance_m']:.1f} | {with_ci(r['success_rate'], r.get('success_ci'))} | "
                f"{_fmt(r['time_to_goal_s'], '.1f')} | {r['failures']} | {worst_building(r)} |")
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
    write_figure(path, fig)
    return path


