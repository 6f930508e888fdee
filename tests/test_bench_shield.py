"""``vunet-gym bench shield`` on a tiny run: its keys (the issue's and the runtime's), in JSON."""

import json

from vunet_gym.bench.shield import SHIELDS, bench_shield, format_bench_shield

KEYS = {"multipath_ms", "early_warning_ms", "naive_multipath_ms", "speedup", "cpu", "isa",
        "runtime", "precision", "multipath_safe_ms", "agreement", "max_prob_diff_fp32",
        "max_prob_diff", "floornet_multipath_ms", "floornet_early_warning_ms"}


def test_bench_shield_keys_on_a_tiny_run(one_torch_thread):
    result = json.loads(json.dumps(bench_shield(decisions=1, naive_decisions=1, width=4)))
    assert KEYS <= set(result)
    assert all(f"{prefix}multipath_lazy_ms" in result for prefix in SHIELDS)
    assert result["runtime"] in ("torch-bf16", "onnxruntime", "torch-fp32")
    assert result["isa"] and result["cpu"]
    assert 0.0 <= result["agreement"] <= 1.0 and result["max_prob_diff_fp32"] >= 0.0
    assert result["multipath_ms"] > 0 and result["speedup"] > 0
    text = format_bench_shield(result)
    assert result["cpu"] in text and "identical to fp32 eager" in text
