"""The calibrated operating point: Clopper-Pearson bounds and the rule that picks a threshold."""

import numpy as np
import pytest

from vunet_gym.evaluation.calibration import choose, miss_bound


def test_the_bound_is_clopper_pearson_and_covers_the_true_rate():
    assert miss_bound(0, 100, 0.95) == pytest.approx(1 - 0.05 ** (1 / 100))  # closed form
    assert miss_bound(5, 5, 0.95) == 1.0
    bounds = [miss_bound(k, 60, 0.95) for k in range(61)]
    assert all(a < b for a, b in zip(bounds[:-1], bounds[1:], strict=True))  # more misses: higher
    rng = np.random.default_rng(0)
    for rate, n in ((0.05, 60), (0.2, 120)):
        draws = rng.binomial(n, rate, 4000)
        below = np.mean([miss_bound(int(k), n, 0.95) < rate for k in draws])
        assert below <= 0.05 + 0.01, (rate, n, below)  # the bound fails at most 5 % of the time
    for bad in ((3, 2, 0.9), (-1, 5, 0.9), (1, 5, 1.0)):
        with pytest.raises(ValueError):
            miss_bound(*bad)


def point(p_min, misses, worst, episodes=180):
    return {"p_min": p_min, "misses": misses, "episodes": episodes,
            "worst_false_stop_rate": worst}


def test_the_rule_certifies_else_minimises_the_bound_within_the_false_stop_budget():
    # certified: the lowest p_min whose bound is under alpha, even if it stops more than others
    pick = choose([point(0.9, 1, 0.05), point(0.8, 2, 0.04), point(0.7, 9, 0.01)], alpha=0.06)
    assert pick["certified"] and pick["p_min"] == 0.8
    assert pick["confidence"] == pytest.approx(1 - 0.05 / 3)
    assert pick["bound"] == pytest.approx(miss_bound(2, 180, 1 - 0.05 / 3))
    # none certified: the lowest bound among the thresholds within the false-stop budget
    pick = choose([point(0.9, 8, 0.05), point(0.8, 12, 0.02), point(0.7, 17, 0.01)])
    assert not pick["certified"] and pick["p_min"] == 0.8 and "lowest bound" in pick["rule"]
    assert [p["p_min"] for p in pick["points"]] == [0.7, 0.8, 0.9]
    # none within the budget either: the most conservative
    pick = choose([point(0.9, 8, 0.05), point(0.7, 17, 0.04)])
    assert pick["p_min"] == 0.9 and "most conservative" in pick["rule"]
    # a threshold whose careful driver was not run is never within the budget
    pick = choose([point(0.9, 14, 0.01), point(0.8, 12, None)])
    assert pick["p_min"] == 0.9 and "lowest bound" in pick["rule"]
    with pytest.raises(ValueError, match="no threshold has reckless"):
        choose([point(0.8, 0, 0.0, episodes=0)])
