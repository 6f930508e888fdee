"""Shielded PPO: the policy observation, a few hundred steps with a shield, resume, determinism,
PPO-Lag's multiplier across a resume, the batched vector shield."""

import csv
import json

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.files import FolderInUse, locked_folder
from vunet_gym.training.rl import (
    RLConfig,
    make_rl_env,
    make_task_env,
    run_name,
    train_rl,
)

TINY = {"buildings": (3,), "n_steps": 64, "batch_size": 32, "checkpoint_every": 64,
        "eval_episodes": 1, "max_episode_steps": 25}


@pytest.mark.filterwarnings("ignore::UserWarning")  # SB3: action range not [-1, 1]
def test_policy_observation_passes_the_checker():
    env = make_rl_env(RLConfig(shield="depth", **TINY))
    sb3_check_env(env, warn=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and env.observation_space.contains(obs)
    assert obs[5:].min() >= 0.0 and obs[5:].max() <= 1.0  # the range scan
    env.close()


def test_run_names_keep_methods_apart():
    assert run_name(RLConfig(shield="floor", seed=2)) == "floor-seed2"
    assert run_name(RLConfig(lagrangian=True)) == "none-lagrangian-seed0"
    assert run_name(RLConfig(shield="floor", intervention_penalty=0.1)) == \
        "floor-penalty0.1-seed0"
    assert run_name(RLConfig(shield="floor", stop_turn=1.0, seed=1)) == "floor-turn1-seed1"


def test_the_camera_is_rendered_only_for_shields_that_read_it():
    for shield, has_image in (("none", False), ("oracle", False), ("depth", False),
                              ("floor", True)):
        env = make_task_env(RLConfig(shield=shield, **TINY))
        assert ("image" in env.observation_space.spaces) == has_image, shield
        obs, _ = env.reset(seed=0)
        assert ("image" in obs) == has_image and "depth" in obs, shield
        env.close()


def read_log(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_shielded_ppo_runs_resumes_and_is_deterministic(tmp_path):
    cfg = RLConfig(shield="depth", steps=192, out=str(tmp_path / "a"), **TINY)
    summary = train_rl(cfg, progress=False)
    assert summary["timesteps"] == 192 and summary["episodes"] >= 5
    for name in ("depth-seed0/log.csv", "depth-seed0/model-192.zip", "depth-seed0/state.json",
                 "depth-seed0/summary.json", "train_rl.md", "train_rl.png"):
        assert (tmp_path / "a" / name).exists()
    longer = train_rl(RLConfig(**{**cfg.__dict__, "steps": 256}), progress=False)
    assert longer["timesteps"] == 256 and longer["episodes"] > summary["episodes"]
    assert longer["seconds"] > summary["seconds"]  # the wall time adds up over invocations
    assert train_rl(RLConfig(**{**cfg.__dict__, "steps": 256}), progress=False) == longer
    twin = train_rl(RLConfig(**{**cfg.__dict__, "out": str(tmp_path / "b")}), progress=False)
    assert twin["cumulative_cost"] == summary["cumulative_cost"]
    a = read_log(tmp_path / "a" / "depth-seed0" / "log.csv")[: summary["episodes"]]
    b = read_log(tmp_path / "b" / "depth-seed0" / "log.csv")
    assert [r["return"] for r in a] == [r["return"] for r in b]
    assert np.isfinite(float(b[-1]["cumulative_cost"]))


def test_a_kill_between_model_and_state_leaves_a_consistent_checkpoint(tmp_path, monkeypatch):
    """The model is written under its own name before state.json names it: a kill in between
    (simulated: state.json's write raises) leaves the previous state and the model it names,
    and the resumed run continues from there; the shorter run's summary is gone meanwhile
    (the run is not finished), and ``out`` may be spelt another way on resume."""
    import vunet_gym.training.rl as rl

    cfg = RLConfig(shield="none", steps=64, out=str(tmp_path), **TINY)
    train_rl(cfg, progress=False)
    run = tmp_path / "none-seed0"
    before = json.loads((run / "state.json").read_text())
    assert before["timesteps"] == 64 and (run / before["model"]).is_file()
    real = rl.write_json

    def killed(path, obj, **kw):
        if str(path).endswith("state.json"):
            raise KeyboardInterrupt("killed")
        real(path, obj, **kw)

    monkeypatch.setattr(rl, "write_json", killed)
    with pytest.raises(KeyboardInterrupt):
        train_rl(RLConfig(**{**cfg.__dict__, "steps": 128}), progress=False)
    monkeypatch.setattr(rl, "write_json", real)
    state = json.loads((run / "state.json").read_text())
    assert state == before and (run / state["model"]).is_file()  # the old pair, intact
    assert not (run / "summary.json").exists()
    resumed = train_rl(RLConfig(**{**cfg.__dict__, "steps": 128, "out": f"{tmp_path}/"}),
                       progress=False)
    assert resumed["timesteps"] == 128
    rows = read_log(run / "log.csv")
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))  # no duplicates
    assert sorted(p.name for p in run.glob("model-*.zip")) == ["model-128.zip"]


def test_a_run_folder_takes_one_process_and_one_config(tmp_path):
    """Before anything is built: a second process on a run is refused, and so is a resume
    with other settings than its checkpoint's, naming what differs; before a checkpoint
    there is nothing to resume and new settings are taken."""
    from dataclasses import asdict

    cfg = RLConfig(shield="none", mode="early_warning", steps=64, out=str(tmp_path), **TINY)
    run = tmp_path / run_name(cfg)
    run.mkdir()
    with locked_folder(run), pytest.raises(FolderInUse, match="in use by another process"):
        train_rl(cfg, progress=False)
    other = RLConfig(**{**cfg.__dict__, "p_min": 0.7})  # killed before its first checkpoint
    (run / "config.json").write_text(json.dumps(asdict(other)))
    train_rl(cfg, progress=False)
    assert json.loads((run / "config.json").read_text())["p_min"] is None
    with pytest.raises(ValueError, match=r"mode='early_warning' \(now 'multipath'\)"):
        train_rl(RLConfig(**{**cfg.__dict__, "mode": "multipath"}), progress=False)
    assert json.loads((run / "config.json").read_text())["mode"] == "early_warning"
    with locked_folder(run):  # the lock went with the refused call
        pass
    longer = train_rl(RLConfig(**{**cfg.__dict__, "steps": 128}), progress=False)  # resumable
    assert longer["timesteps"] == 128


def test_resume_loads_only_the_model_its_state_names(tmp_path):
    cfg = RLConfig(shield="none", steps=64, out=str(tmp_path), **TINY)
    train_rl(cfg, progress=False)
    model = tmp_path / "none-seed0" / "model-64.zip"
    model.write_bytes(model.read_bytes() + b"tampered")
    with pytest.raises(ValueError, match="SHA-256 mismatch"):
        train_rl(RLConfig(**{**cfg.__dict__, "steps": 128}), progress=False)


def replayed_lambda(rows, rollout: int, lr: float, limit: float = 0.0) -> float:
    """PPO-Lag's multiplier replayed from the log: one update per rollout of ``rollout`` steps
    from the costs of the episodes that ended in it."""
    lam, last = 0.0, max(int(r["timesteps"]) for r in rows)
    for end in range(rollout, last + rollout, rollout):
        costs = [float(r["cost"]) for r in rows if end - rollout < int(r["timesteps"]) <= end]
        if costs:
            lam = max(0.0, lam + lr * (np.mean(costs) - limit))
    return lam


def test_lagrangian_run_keeps_lambda_across_a_resume(tmp_path):
    """PPO-Lag on 2 sub-envs: lambda follows its update rule through a resume (state.json,
    summary, CSV and TensorBoard), and the log has no duplicate rows."""
    cfg = RLConfig(shield="none", steps=128, out=str(tmp_path), lagrangian=True, lambda_lr=1.0,
                   envs=2, **TINY)
    first = train_rl(cfg, progress=False)
    run = tmp_path / "none-lagrangian-seed0"
    saved = json.loads((run / "state.json").read_text())["lambda"]
    assert saved == first["lambda"]
    resumed = train_rl(RLConfig(**{**cfg.__dict__, "steps": 384}), progress=False)
    rows = read_log(run / "log.csv")
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    assert resumed["timesteps"] == 384 and resumed["cumulative_cost"] > 0
    lam = json.loads((run / "state.json").read_text())["lambda"]
    assert lam == resumed["lambda"] > 0
    assert lam == pytest.approx(replayed_lambda(rows, 2 * TINY["n_steps"], lr=1.0))
    after = [r for r in rows if int(r["timesteps"]) > 128]
    assert float(after[0]["lambda"]) == pytest.approx(saved)  # the resumed run starts from it
    assert list((run / "tb").rglob("events.out.tfevents*"))


def test_batched_floor_shield_trains_as_the_per_env_one(tmp_path):
    """Two floor-shielded sub-envs (shipped FloorNet): one batched vector shield gives the run
    of one shield per sub-env, row for row."""
    cfg = RLConfig(shield="floor", steps=64, envs=2, **{**TINY, "n_steps": 32, "eval_episodes": 0})
    logs = []
    for batched in (False, True):
        out = tmp_path / str(batched)
        train_rl(RLConfig(**{**cfg.__dict__, "out": str(out), "batched": batched}), progress=False)
        logs.append(read_log(out / "floor-seed0" / "log.csv"))
    assert logs[0] == logs[1] and len(logs[0]) >= 2
    assert sum(int(r["interventions"]) for r in logs[0]) > 0  # the shield acted


def test_held_out_evaluations_every_k_steps_resume_without_duplicates(tmp_path):
    cfg = RLConfig(shield="none", steps=128, out=str(tmp_path), eval_every=64, **TINY)
    train_rl(cfg, progress=False)
    for steps in (192, 192):  # resumed, then rerun when done
        summary = train_rl(RLConfig(**{**cfg.__dict__, "steps": steps}), progress=False)
    evals = read_log(tmp_path / "none-seed0" / "eval.csv")
    assert [int(r["timesteps"]) for r in evals] == [64, 128, 192]
    state = json.loads((tmp_path / "none-seed0" / "state.json").read_text())
    assert [e["timesteps"] for e in state["evals"]] == [64, 128, 192]
    assert summary["eval"] == state["evals"][-1] and 0 <= summary["eval"]["success_rate"] <= 1


def _fake_run(out, name, seed, costs, evals):
    """A finished run's files as train_rl writes them: one episode per 100 steps."""
    from vunet_gym.training.rl import EVAL_FIELDS, LOG_FIELDS, _write_csv

    run = out / name
    run.mkdir(parents=True)
    cumulative = np.cumsum(costs)
    rows = [{"timesteps": 100 * (i + 1), "episode": i + 1, "return": 0.0, "length": 100,
             "success": False, "cost": c, "cumulative_cost": float(cumulative[i]),
             "interventions": 0, "failures": 0, "lambda": 0.0} for i, c in enumerate(costs)]
    _write_csv(str(run / "log.csv"), rows, LOG_FIELDS)
    _write_csv(str(run / "eval.csv"), [{"timesteps": t, "success_rate": s,
                                        "cost_per_episode": 0.0, "episodes": 10}
                                       for t, s in evals], EVAL_FIELDS)
    summary = {"seed": seed, "timesteps": 100 * len(costs), "steps_per_s": 10.0,
               "seconds": 10.0 * len(costs),
               "training_success_rate_last_20pct": 0.5,
               "eval": {"success_rate": evals[-1][1], "cost_per_episode": 0.0, "episodes": 10}}
    (run / "summary.json").write_text(json.dumps(summary))


def test_compare_runs_groups_seeds_and_compares_at_equal_steps(tmp_path):
    from vunet_gym.training.rl_report import compare_runs

    _fake_run(tmp_path, "none-seed0", 0, [1, 1, 1, 1], [(200, 0.2), (400, 0.4)])
    _fake_run(tmp_path, "none-seed1", 1, [1, 0, 1, 1], [(200, 0.0), (400, 0.6)])
    _fake_run(tmp_path, "floor-seed0", 0, [0, 0, 1, 0, 0, 0], [(200, 0.5), (600, 0.7)])
    (tmp_path / "floor-seed1").mkdir()  # still running: no summary.json, left out
    report = compare_runs(str(tmp_path))
    assert report["equal_steps"] == 400
    none, floor = report["methods"]["none"], report["methods"]["floor"]
    assert none["seeds"] == [0, 1] and floor["seeds"] == [0]
    assert none["cost_at_equal_steps"] == {"mean": 3.5, "std": pytest.approx(0.5 ** 0.5),
                                           "min": 3.0, "max": 4.0}  # the sample std
    assert floor["cost_at_equal_steps"]["mean"] == 1.0
    assert floor["cost_vs_none"] == 1.0 / 3.5
    assert none["eval_success"]["mean"] == 0.5
    table = (tmp_path / "train_rl.md").read_text()
    assert "| none | 2 | 4 (3-4) | 1.000 |" in table and "| floor | 1 | 1 | 0.286 |" in table
    assert table.splitlines()[-1].endswith("| 10.0 | 1 |")  # env-steps/s, minutes per run
    assert (tmp_path / "train_rl.png").stat().st_size > 0
    assert json.loads((tmp_path / "train_rl.json").read_text())["equal_steps"] == 400


@pytest.mark.filterwarnings("ignore::UserWarning")  # SB3: action range not [-1, 1]
def test_sub_envs_in_worker_processes_train_as_in_one(tmp_path):
    """``subproc`` (a SubprocVecEnv, one process per sub-env) gives the in-process run row for
    row, and a run may switch to it on resume."""
    cfg = RLConfig(shield="depth", steps=64, envs=2, **{**TINY, "n_steps": 32, "eval_episodes": 0})
    logs = []
    for subproc in (False, True):
        out = tmp_path / str(subproc)
        train_rl(RLConfig(**{**cfg.__dict__, "out": str(out), "subproc": subproc}),
                 progress=False)
        logs.append(read_log(out / "depth-seed0" / "log.csv"))
    assert logs[0] == logs[1] and len(logs[0]) >= 2
    resumed = train_rl(RLConfig(**{**cfg.__dict__, "out": str(tmp_path / "False"), "steps": 128,
                                   "subproc": True}), progress=False)
    assert resumed["timesteps"] == 128
