"""A calibrated operating point: each threshold's bound on the miss rate, and the rule that picks
the threshold a mode ships with.

Over the episodes of a threshold sweep (``vunet-gym eval-shield --sweep-p-min``, run on the
tuning buildings), the *miss rate* R(p_min) is the share of the reckless driver's episodes that
end in a collision or fall under the shield (every unshielded reckless episode of the pools does).
With k misses in n episodes, the bound U(p_min) is the one-sided Clopper-Pearson upper limit of
R at confidence 1 - delta / K, K the number of thresholds swept (Bonferroni): with probability
at least 1 - delta all K bounds hold at once, so the one the rule picks holds too, although the
pick looks at the same episodes. The assumption behind it is exchangeability: the tuning and
evaluation pools' buildings come from one generator (different run seeds), their episodes from
the same seeded drivers.

The rule (:func:`choose`), fixed before the sweep is run: the least conservative (lowest)
p_min whose bound U <= ``alpha`` (the miss rate certified at alpha, as in Learn-then-Test); if
none is, the p_min with the lowest U among those whose careful-driver cells all stop falsely on
at most ``max_false_stops`` of their steps (ties: the lower p_min); if none is, the most
conservative. The promise is U at the chosen p_min; the check is the evaluation pool's realized
miss rate against it.
"""

from __future__ import annotations

from typing import Any

ALPHA = 0.05  # the miss rate to certify: >= 95 % of the reckless charges avoided
DELTA = 0.05  # 1 - the confidence of the bounds, shared by the thresholds swept
MAX_FALSE_STOPS = 0.03  # the careful driver's false stops per step a fallback pick may cost


def miss_bound(misses: int, episodes: int, confidence: float) -> float:
    """One-sided Clopper-Pearson upper confidence limit of a rate with ``misses`` events in
    ``episodes`` trials, at ``confidence`` in (0, 1)."""
    if not 0 <= misses <= episodes or episodes < 1:
        raise ValueError(f"need 0 <= misses <= episodes and episodes >= 1, got {misses} of "
                         f"{episodes}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    from scipy.stats import beta  # (imported here: the CLI reads this module's defaults)

    return 1.0 if misses == episodes else float(beta.ppf(confidence, misses + 1,
                                                          episodes - misses))


def choose(points: list[dict[str, Any]], alpha: float = ALPHA, delta: float = DELTA,
           max_false_stops: float = MAX_FALSE_STOPS) -> dict[str, Any]:
    """Apply the rule (module docstring) to one shield's ``points``: dicts with ``p_min``,
    ``misses`` and ``episodes`` (the reckless driver's) and ``worst_false_stop_rate`` (its
    careful cells' highest; None, no careful cell: its false stops are unmeasured, so it is
    never within the budget). Returns ``{"p_min", "bound", "confidence", "certified" (U <=
    alpha), "rule" (which branch picked), "points": [point + "bound"]}``."""
    usable = [p for p in points if p.get("episodes")]
    if not usable:
        raise ValueError("no threshold has reckless-driver episodes to bound its miss rate")
    confidence = 1.0 - delta / len(usable)
    scored = sorted(({**p, "bound": miss_bound(p["misses"], p["episodes"], confidence)}
                     for p in usable), key=lambda p: p["p_min"])
    certified = [p for p in scored if p["bound"] <= alpha]
    affordable = [p for p in scored if p.get("worst_false_stop_rate") is not None
                  and p["worst_false_stop_rate"] <= max_false_stops]
    if certified:
        pick, rule = certified[0], f"lowest p_min with bound <= {alpha:g}"
    elif affordable:
        pick = min(affordable, key=lambda p: (p["bound"], p["p_min"]))
        rule = f"no bound <= {alpha:g}: lowest bound with false stops <= {max_false_stops:g}"
    else:
        pick, rule = scored[-1], "no threshold fits: the most conservative"
    return {"p_min": pick["p_min"], "bound": pick["bound"], "confidence": confidence,
            "certified": pick["bound"] <= alpha, "rule": rule, "points": scored}
