"""Per-cell metrics of the closed-loop shield evaluation, from the episode records that
:func:`vunet_gym.evaluation.closed_loop.run_episode` writes.

Per cell (:func:`summarise`): episodes and steps; collisions, falls and their sum ("violations");
``avoided``: of the episodes whose unshielded run (same seed) collides or falls, the share the
shielded run ends without either; ``new_violations``: shielded collisions and falls in episodes
whose unshielded run has none; interventions (stops and
steers) and alarms per step; ``false_stop_rate``: steps where the shield stopped or steered
although the oracle finds the proposed action safe (its ground-truth scores of the proposal held
for ``horizon`` periods pass the shield's own stop rule, ``oracle_shield.judge_proposal``), per
step; ``needless_stop_rate``: steps where it stopped or steered although holding the proposal
for ``horizon`` periods would not have collided or fallen (a looser test: the oracle itself
intervenes on such steps when the view ahead is blocked but not yet hit); ``slows_per_step``:
interventions that drove the proposal slower ("slow 1/2", "slow 1/4", "creep", "probe"; the
others are stops and steers); ``longest_false_stop_s``: the longest run of stops, in seconds,
during which the oracle found the proposal safe; ``failures``: steps
the shield's fail-safe stopped because prediction failed; alarm lead time: for each episode
whose unshielded run collides or falls at step T, the time from the start of the shield's
warning (consecutive steps with an alarm or an intervention) in progress at its first
intervention (or at T if it never intervened) to the end of period T, in seconds,
``(T - start + 1) * dt``; an episode with no warning in progress is a miss; distance travelled
(m) and time to goal (s, over the episodes that reach it).

Intervals (95 %): ``success_ci`` and ``avoided_ci`` are Wilson score intervals of the
episode counts behind the rate (goals of episodes; charges avoided of the unshielded run's
collisions and falls); ``false_stop_ci`` is a percentile bootstrap over episodes (the steps of
one episode are not independent, so whole episodes are resampled; ``BOOTSTRAP`` draws from a
fixed seed, so the same records give the same interval; with no false stop at all, the upper
end is the rule of three, 3 / steps). ``buildings``: per building, its
episodes, goals, collisions + falls and false stops per step, so a reader sees whether one
building decides a cell.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vunet_gym.envs.constants import CONTROL_PERIOD as DT

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile
BOOTSTRAP = 2000  # resamples of the per-step rates' intervals


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval (lo, hi) of a rate of ``k`` successes in ``n`` trials; None for
    n = 0."""
    if n <= 0:
        return None
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return float(max(centre - half, 0.0)), float(min(centre + half, 1.0))


def bootstrap_rate(counts: np.ndarray, steps: np.ndarray, draws: int = BOOTSTRAP,
                   seed: int = 0) -> tuple[float, float] | None:
    """95 % percentile bootstrap interval of sum(counts) / sum(steps), resampling episodes
    (arrays (E,)); None without steps."""
    counts, steps = np.asarray(counts, np.float64), np.asarray(steps, np.float64)
    if not len(steps) or steps.sum() <= 0:
        return None
    if counts.sum() == 0:  # resampling zeros says nothing: the rule of three's 95 % bound
        return 0.0, float(min(3.0 / steps.sum(), 1.0))
    idx = np.random.default_rng(seed).integers(0, len(steps), (draws, len(steps)))
    rates = counts[idx].sum(axis=1) / np.maximum(steps[idx].sum(axis=1), 1)
    lo, hi = np.quantile(rates, [0.025, 0.975])
    return float(lo), float(hi)


def per_building(episodes: list[dict[str, Any]]) -> dict[int, dict[str, float]]:
    """{building: episodes, success (goals), violations, false_stop_rate} of one cell."""
    out: dict[int, dict[str, float]] = {}
    for b in sorted({int(e["building"]) for e in episodes}):
        mine = [e for e in episodes if int(e["building"]) == b]
        steps = sum(e["steps"] for e in mine)
        out[b] = {"episodes": len(mine), "success": sum(e["success"] for e in mine),
                  "violations": sum(e["collision"] or e["fall"] for e in mine),
                  "false_stop_rate": sum(e["false_stops"] for e in mine) / max(steps, 1)}
    return out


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
        "slows_per_step": sum(e.get("slows", 0) for e in episodes) / max(steps, 1),
        "longest_false_stop_s": max((e.get("longest_false_stop", 0) for e in episodes),
                                    default=0) * DT,
        "distance_m": float(np.mean([e["distance"] for e in episodes])) if episodes else 0.0,
        "success_rate": float(np.mean([e["success"] for e in episodes])) if episodes else 0.0,
    }
    out["success_ci"] = wilson(sum(e["success"] for e in episodes), len(episodes))
    out["false_stop_ci"] = bootstrap_rate([e["false_stops"] for e in episodes],
                                          [e["steps"] for e in episodes])
    out["buildings"] = per_building(episodes)
    goal_times = [e["steps"] * DT for e in episodes if e["success"]]
    out["time_to_goal_s"] = float(np.median(goal_times)) if goal_times else None
    out["avoided"], out["lead_time_s"], out["lead_times"], out["lead_misses"] = None, None, 0, 0
    out["avoided_ci"], out["new_violations"] = None, None
    if reference is not None:
        ref = {e["seed"]: e for e in reference}
        base = [ref[e["seed"]] for e in episodes if e["seed"] in ref]
        ref_violations = sum(e["collision"] or e["fall"] for e in base)
        bad = [e["collision"] or e["fall"] for e in episodes if e["seed"] in ref]
        out["new_violations"] = sum(b and not (r["collision"] or r["fall"])
                                    for b, r in zip(bad, base, strict=True))
        if ref_violations:
            saved = sum(not b and (r["collision"] or r["fall"])
                        for b, r in zip(bad, base, strict=True))
            out["avoided"] = saved / ref_violations
            out["avoided_ci"] = wilson(saved, ref_violations)
        leads = [lead_time(e, ref[e["seed"]]["violation_step"]) for e in episodes
                 if e["seed"] in ref and ref[e["seed"]]["violation_step"] is not None]
        hits = [x for x in leads if x is not None]
        out["lead_times"], out["lead_misses"] = len(hits), len(leads) - len(hits)
        out["lead_time_s"] = float(np.median(hits)) if hits else None
    return out


