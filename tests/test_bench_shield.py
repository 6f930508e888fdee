"""``vunet-gym bench shield`` on a tiny run: the naive loop and the shields' batched decisions
compute the same probabilities, the figures are what they say they are, and the comparison
with fp32 reads only the entries both decisions scored."""

import json

import numpy as np
import pytest

from vunet_gym.bench.shield import SHIELDS, _compare, bench_shield, format_bench_shield
from vunet_gym.models import runtime as rt


def verdict(p: np.ndarray, scored: np.ndarray, source: str = "proposed") -> dict:
    return {"executed": np.zeros(2, np.float32), "source": source, "alarm": False, "stop": False,
            "probabilities": np.where(scored, p, 0.0).astype(np.float32), "scored": scored}


def test_compare_reads_only_the_entries_both_scored():
    p = np.full((3, 5), 0.9)
    every, some = np.ones((3, 5), bool), np.ones((3, 5), bool)
    some[1:, 1:] = False  # a lazy decision: the other rows' rollouts unscored (0 there)
    near = p.copy()
    near[0, 2] += 0.01
    runs = {("", "multipath"): [verdict(near, some), verdict(p, every, "stop")]}
    reference = {("", "multipath"): [verdict(p, every), verdict(p, every)]}
    agreement, diff = _compare(runs, reference)
    assert agreement == 0.5  # the second decision differs (its source)
    assert diff == pytest.approx(0.01, abs=1e-6)  # not 0.9, the unscored entries' gap


def test_bench_shield_on_a_tiny_run(one_torch_thread, monkeypatch):
    monkeypatch.delenv(rt.ENV_VAR, raising=False)
    result = json.loads(json.dumps(bench_shield(decisions=1, naive_decisions=1, width=4)))
    assert (result["runtime"], result["precision"]) == ("torch-fp32", "fp32")  # the default
    assert result["weights"] == "random-init" and result["width"] == 4
    assert result["isa"] and result["cpu"]
    # on fp32 the reference is the run itself: lazy and eager decide alike, to float rounding
    assert result["agreement"] == 1.0 and result["max_prob_diff_fp32"] <= 1e-5
    # the naive loop (no shared work, fp32 eager source modules) scores what the shield does
    assert result["max_prob_diff"] <= 1e-3
    for prefix in SHIELDS:
        assert result[f"{prefix}speedup"] == pytest.approx(
            result["naive_multipath_ms"] / result[f"{prefix}multipath_ms"])
        assert result[f"{prefix}multipath_lazy_ms"] > 0 and result[f"{prefix}early_warning_ms"] > 0
    text = format_bench_shield(result)
    assert result["cpu"] in text and "torch-fp32 (fp32)" in text
    assert "decisions identical to fp32 eager: 100.0 %" in text
