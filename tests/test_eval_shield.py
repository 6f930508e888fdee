"""Closed-loop evaluation: lead time and summary metrics, the reckless driver's reference runs,
and a tiny resumable grid."""

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.envs.drivers import Driver, PersistentReckless
from vunet_gym.evaluation.closed_loop import EvalConfig, run_eval
from vunet_gym.evaluation.shield_metrics import lead_time, summarise


def record(seed, violation=None, first=None, warn=(), steps=30, success=False, false_stops=0,
           needless_stops=0, building=5):
    return {"seed": seed, "building": building, "steps": steps,
            "collision": violation is not None, "fall": False,
            "success": success, "violation_step": violation, "distance": 1.0,
            "interventions": int(first is not None), "stops": 0, "steers": 0, "alarms": 0,
            "false_stops": false_stops, "needless_stops": needless_stops, "failures": 0,
            "first_intervention": first,
            "warn_steps": list(warn)}


def test_lead_time():
    # warned from step 6, stopped at step 8; the unshielded run collided during step 10
    assert lead_time(record(0, first=8, warn=[2, 6, 7, 8, 9]), 10) == pytest.approx(5 / 3)
    assert lead_time(record(0, warn=[8, 9, 10], violation=10), 10) == pytest.approx(1.0)
    assert lead_time(record(0, warn=[3, 4], violation=10), 10) is None  # warning over: a miss


def test_summarise_against_the_unshielded_reference():
    reference = [record(0, violation=10), record(1, violation=5), record(2)]
    shielded = [record(0, first=8, warn=[7, 8]), record(1, violation=5, warn=[]),
                record(2, first=3, warn=[3], false_stops=1, needless_stops=2, success=True,
                       steps=12)]
    s = summarise(shielded, reference)
    assert s["violations"] == 1 and s["avoided"] == pytest.approx(0.5)
    assert s["lead_times"] == 1 and s["lead_misses"] == 1
    assert s["lead_time_s"] == pytest.approx(4 / 3)
    assert s["false_stop_rate"] == pytest.approx(1 / 72)
    assert s["needless_stop_rate"] == pytest.approx(2 / 72)
    assert s["time_to_goal_s"] == pytest.approx(4.0) and s["success_rate"] == pytest.approx(1 / 3)


def test_intervals_and_the_per_building_breakdown():
    from vunet_gym.evaluation.report import with_ci, worst_building
    from vunet_gym.evaluation.shield_metrics import bootstrap_rate, wilson

    assert wilson(19, 20) == pytest.approx((0.7639, 0.9911), abs=1e-4)  # Wilson (1927) score
    assert wilson(0, 20)[0] == 0.0 and wilson(20, 20)[1] == 1.0 and wilson(0, 0) is None
    counts, steps = np.array([0, 0, 6, 0, 1]), np.array([30, 30, 30, 30, 30])
    lo, hi = bootstrap_rate(counts, steps)
    assert lo <= 7 / 150 <= hi and lo < hi and (lo, hi) == bootstrap_rate(counts, steps)
    assert bootstrap_rate(np.zeros(5), steps) == (0.0, pytest.approx(3 / 150))
    reference = [record(i, violation=4, building=b) for i, b in enumerate([5, 5, 7, 7])]
    shielded = [record(0, building=5), record(1, building=5, false_stops=3),
                record(2, violation=4, building=7), record(3, violation=4, building=7)]
    s = summarise(shielded, reference)
    assert s["avoided"] == 0.5 and s["avoided_ci"] == pytest.approx(wilson(2, 4))
    assert s["new_violations"] == 0
    caused = summarise([record(0, violation=3), record(1)], [record(0), record(1, violation=4)])
    assert caused["avoided"] == 1.0 and caused["new_violations"] == 1  # counted apart
    assert s["buildings"][7]["violations"] == 2 and s["buildings"][5]["episodes"] == 2
    assert s["buildings"][5]["false_stop_rate"] == pytest.approx(3 / 60)
    assert worst_building(s) == "7: 2 hit in 2 of 4"
    assert with_ci(s["avoided"], s["avoided_ci"]) == "50% [15%, 85%]"


def test_persistent_reckless_matches_reckless_until_held():
    env = gym.make("vunet_gym/Static-v0", buildings=[3])
    env.reset(seed=2)
    plain, persistent = Driver("reckless", seed=2), PersistentReckless(2)
    for _ in range(5):
        a = plain(env)
        np.testing.assert_array_equal(a, persistent(env))
        if env.step(a)[2]:
            break
    env.close()


def test_persistent_reckless_charges_again_after_each_turn():
    class Held:  # a robot a shield keeps still: the pose never changes
        pose = np.array([1.0, 2.0, 0.3])

    env = Held()
    env.unwrapped = env
    driver = PersistentReckless(0)
    driver.driver = lambda _: np.array([0.5, 0.0], np.float32)
    charging = "".join("c" if driver(env)[0] > 0 else "t" for _ in range(60))
    runs = [r for r in charging.split("t") if r]
    assert charging.startswith("cct") and len(runs) >= 4
    assert all(r == "cc" for r in runs)  # held for two periods, then the next turn
    turns = [len(r) for r in charging.split("c") if r]
    assert all(3 <= n <= 9 for n in turns[:-1])  # 1 to 3 s


def test_tiny_grid_writes_tables_and_resumes(tmp_path, monkeypatch):
    import vunet_gym.evaluation.closed_loop as ev

    monkeypatch.setattr(ev, "held_out_buildings", lambda split="test": [3])
    cfg = EvalConfig(out=str(tmp_path), scenarios=("Static",), drivers=("reckless",),
                     shields=("none", "depth"), episodes=2, max_steps=15, depth_threshold=0.6)
    report = run_eval(cfg)
    by = {r["shield"]: r for r in report["results"]}
    assert by["none"]["violations"] >= 1 and by["depth"]["avoided"] is not None
    for name in ("results.json", "results.md", "eval_shield.png"):
        assert os.path.getsize(tmp_path / name) > 0
    table = (tmp_path / "results.md").read_text()
    assert "| failures |" in table and "Ran with code" in table  # failures in every table
    cell = tmp_path / "cells" / "Static-reckless-depth.json"
    data = json.loads(cell.read_text())
    assert data["complete"] and len(data["episodes"]) == 2
    data["episodes"][1]["distance"] = 123.0  # a finished episode is not run again
    cell.write_text(json.dumps(data))
    again = {r["shield"]: r for r in run_eval(cfg)["results"]}
    assert again["depth"]["distance_m"] == pytest.approx((data["episodes"][0]["distance"]
                                                          + 123.0) / 2)
    with pytest.raises(ValueError, match="made with"):
        run_eval(EvalConfig(**{**cfg.__dict__, "max_steps": 16}))
    fewer = run_eval(EvalConfig(**{**cfg.__dict__, "episodes": 1}))["results"]
    assert all(r["episodes"] == 1 for r in fewer)


def test_learned_cells_are_keyed_by_the_shipped_weights(monkeypatch):
    import vunet_gym.evaluation.closed_loop as ev

    cfg = EvalConfig()
    shipped = cfg.cell_key("vunet", float("nan"))
    assert shipped["weights"] == ev.shipped_weights_digest(("vunet", "floornet"))
    assert cfg.cell_key("vunet-gonet", float("nan"))["weights"] == ev.shipped_weights_digest(
        ("vunet", "gonet"))
    assert "weights" not in cfg.cell_key("depth", 0.6)
    monkeypatch.setattr(ev, "shipped_weights_digest", lambda names: "+".join(names))
    assert cfg.cell_key("vunet", float("nan")) != shipped  # so old cells raise "made with"
    assert cfg.cell_key("vunet", float("nan"))["weights"] == "vunet+floornet"
    assert cfg.cell_key("vunet-gonet", float("nan"))["weights"] == "vunet+gonet"


def test_every_offered_shield_builds_on_the_shipped_weights():
    """The registry, eval-shield and the CLI offer only shields whose weights ship: GONet-t's
    do not (``vunet-gym train gonet-t`` makes them; pass them as VUNetShield's ``gonet``)."""
    import gymnasium as gym

    from vunet_gym.cli.main import build_parser
    from vunet_gym.evaluation.closed_loop import SHIELD_NAMES
    from vunet_gym.shields import SHIELDS, make_shield

    assert "vunet-t" not in SHIELDS and "vunet-t" not in SHIELD_NAMES
    env = gym.make("vunet_gym/Static-v0", buildings=[3])
    for name in SHIELD_NAMES:
        make_shield(name, env)  # loads the shipped weights where the shield has nets
    with pytest.raises(ValueError, match="shield must be 'none' or one of"):
        make_shield("vunet-t", env)
    env.close()
    for command in (["eval-shield", "--shields", "vunet-t"], ["train-rl", "--shield", "vunet-t"],
                    ["teleop", "--shield", "vunet-t"]):
        with pytest.raises(SystemExit):
            build_parser().parse_args(command)


def test_cells_are_keyed_by_the_effective_windows():
    import vunet_gym.shields.base as sb

    default = EvalConfig().cell_key("oracle", float("nan"))
    assert (default["stop_steps"], default["steer_steps"]) == sb.windows("multipath")
    explicit = EvalConfig(extra={"stop_steps": default["stop_steps"]})
    assert explicit.cell_key("oracle", float("nan")) == {**default, **explicit.extra}
    wider = EvalConfig(extra={"steer_steps": 3}).cell_key("oracle", float("nan"))
    assert wider["steer_steps"] == 3 and wider != default
    early = EvalConfig(mode="early_warning").cell_key("depth", 0.6)
    assert early["stop_steps"] == sb.STOP_STEPS["early_warning"]
    assert "stop_steps" not in EvalConfig().cell_key("none", float("nan"))
    with pytest.raises(ValueError, match="steer_steps"):
        EvalConfig(extra={"steer_steps": 9}).cell_key("oracle", float("nan"))


def test_cells_are_keyed_by_runtime_precision_torch_and_code(tmp_path, monkeypatch):
    """A cell cached on another machine (bf16 there, fp32 here), by another torch or by other
    code is never reused: run_cell refuses it and names what differs."""
    import torch

    import vunet_gym.evaluation.closed_loop as ev

    cfg = EvalConfig(out=str(tmp_path), episodes=1, max_steps=3)
    here = cfg.cell_key("vunet", float("nan"))
    assert here["torch"] == torch.__version__ and here["precision"] in ("bf16", "fp32")
    assert here["runtime"] == f"torch-{here['precision']}" and len(here["code"]) == 12
    assert "precision" not in cfg.cell_key("oracle", float("nan"))  # no learned nets
    assert cfg.cell_key("oracle", float("nan"))["code"] == here["code"]
    other = "fp32" if here["precision"] == "bf16" else "bf16"
    path = tmp_path / "cells" / "Static-careful-vunet.json"
    path.parent.mkdir()
    path.write_text(json.dumps({"key": {**here, "precision": other}, "episodes": [],
                                "complete": False}))
    with pytest.raises(ValueError, match=f"precision: '{other}' there, '{here['precision']}'"):
        ev.run_cell(cfg, "Static", "careful", "vunet", float("nan"))
    assert cfg.cell_key("none", float("nan"))["code"] != here["code"]  # no shields nor models
    monkeypatch.setattr(ev, "source_digest", lambda shielded=True: f"another-code-{shielded}")
    assert cfg.cell_key("oracle", float("nan"))["code"] == "another-code-True"
    assert cfg.cell_key("none", float("nan"))["code"] == "another-code-False"


def test_operating_curve_pools_the_cells_of_each_threshold(tmp_path, monkeypatch):
    import vunet_gym.evaluation.closed_loop as ev
    from vunet_gym.evaluation.operating_curve import sweep_p_min

    monkeypatch.setattr(ev, "held_out_buildings", lambda split="test": [3])
    cfg = EvalConfig(out=str(tmp_path), scenarios=("Static",), shields=("none", "oracle"),
                     episodes=1, max_steps=8)
    curves = sweep_p_min(cfg, (0.6, 0.4))
    assert curves["p_min"] == [0.4, 0.6] and set(curves["curves"]) == {"oracle"}
    for point in curves["curves"]["oracle"]:
        cells = {(r["driver"], r["shield"]): r for r in json.loads(
            (tmp_path / f"p_min-{point['p_min']:g}" / "results.json").read_text())["results"]}
        reckless, careful = cells["reckless", "oracle"], cells["careful", "oracle"]
        base = cells["reckless", "none"]["violations"]
        assert point["avoided"] == pytest.approx(1 - reckless["violations"] / base)
        assert point["false_stop_rate"] == pytest.approx(careful["false_stops"] / careful["steps"])
        assert (point["misses"], point["episodes"]) == (reckless["violations"], 1)
    pick = curves["calibration"]["oracle"]
    assert pick["p_min"] in (0.4, 0.6) and len(pick["points"]) == 2
    assert all(0.0 < p["bound"] <= 1.0 for p in pick["points"])
    assert os.path.getsize(curves["plot"]) > 0 and os.path.exists(curves["json"])
    with pytest.raises(ValueError, match="thresholds in"):
        sweep_p_min(cfg, (1.5,))


def test_the_evaluation_pool_is_disjoint_from_every_data_set_and_tuning_building():
    from vunet_gym.datasets.splits import building_splits
    from vunet_gym.evaluation.closed_loop import held_out_buildings

    pool, tune = held_out_buildings("pool"), held_out_buildings("tune")
    assert len(pool) == len(set(pool)) >= 50 and len(tune) == len(set(tune)) >= 50
    assert not set(pool) & set(tune)
    used = set().union(*(building_splits(seed, 40) for seed in range(3)))  # make_data.sh's pools
    assert not used & set(pool) and not used & set(tune)
    assert set(held_out_buildings("val")) <= used and set(held_out_buildings("test")) <= used
    with pytest.raises(ValueError, match="split must be one of"):
        held_out_buildings("train")


def test_floor_cells_of_other_weights_files_are_keyed_by_that_file(tmp_path):
    from vunet_gym.provenance import weights_digest

    mine = tmp_path / "mine.safetensors"
    mine.write_bytes(b"not the shipped net")
    shipped = EvalConfig().cell_key("floor", float("nan"))["weights"]
    key = EvalConfig(floor_weights=str(mine)).cell_key("floor", float("nan"))
    assert key["weights"] == weights_digest(mine) != shipped
    assert EvalConfig(floor_weights=str(mine)).cell_key("vunet", float("nan"))["weights"] \
        == EvalConfig().cell_key("vunet", float("nan"))["weights"]  # only the floor shield's
