"""Per-cell metrics of the closed-loop shield evaluation, from the episode records that
:func:`vunet_gym.evaluation.closed_loop.run_episode` writes.

Per cell (:func:`summarise`): episodes and steps; collisions, falls and their sum ("violations");
``avoided`` = 1 - violations / violations without a shield (same seeds); interventions (stops and
steers) and alarms per step; ``false_stop_rate``: steps where the shield stopped or steered
although the oracle finds the proposed action safe (its ground-truth scores of the proposal held
for ``horizon`` periods pass the shield's own stop rule, ``oracle_shield.judge_proposal``), per
step; ``needless_stop_rate``: steps where it stopped or steered although holding the proposal
for ``horizon`` periods would not have collided or fallen (a looser test: the oracle itself
intervenes on such steps when the view ahead is blocked but not yet hit); ``slows_per_step``:
interventions that drove the proposal slower ("slow 1/2", "slow 1/4", "creep"; the others are
stops and steers); ``longest_false_stop_s``: the longest run of stops, in seconds, during which
the oracle found the proposal safe; ``failures``: steps
the shield's fail-safe stopped because prediction failed; alarm lead time: for each episode
whose unshielded run collides or falls at step T, the time from the start of the shield's
warning (consecutive steps with an alarm or an intervention) in progress at its first
intervention (or at T if it never intervened) to the end of period T, in seconds,
``(T - start + 1) * dt``; an episode with no warning in progress is a miss; distance travelled
(m) and time to goal (s, over the episodes that reach it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vunet_gym.envs.constants import CONTROL_PERIOD as DT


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


