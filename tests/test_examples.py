"""Every script in examples/ runs, for real, with tiny step counts, and does what it says
(the docs include these files, so they cannot go stale)."""

import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def run_example(name: str, *args: str, timeout: int = 180) -> str:
    """Run ``examples/<name>`` with ``args`` in a fresh interpreter, one torch thread; stdout."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{name} failed:\n{done.stdout}\n{done.stderr[-3000:]}"
    return done.stdout


def test_every_example_has_a_test():
    tested = {"ppo_vecshield.py", "teleop_policy.py", "custom_shield.py", "generate_data.py",
              "evaluate_shield.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_ppo_vecshield_trains_under_the_batched_shield(tmp_path):
    out = run_example("ppo_vecshield.py", "--envs", "2", "--steps", "32", "--out", str(tmp_path))
    m = re.search(r"ppo_vecshield: (\d+) env steps on 2 envs, (\d+) shield interventions, "
                  r"(\d+) collisions or falls; model saved to (\S+)", out)
    assert m, out
    assert int(m[1]) == 32
    assert int(m[2]) <= 32 and int(m[3]) <= 32
    model = Path(m[4])
    assert model == tmp_path / "ppo_vecshield.zip" and zipfile.is_zipfile(model)
    assert "policy.pth" in zipfile.ZipFile(model).namelist()  # an SB3 PPO save


@pytest.mark.parametrize("mode", ["multipath", "early_warning"])
def test_teleop_policy_is_shielded(mode):
    out = run_example("teleop_policy.py", "--steps", "30", "--mode", mode)
    m = re.search(r"teleop_policy: 30 steps in vunet_gym/Crossing-v0 \((\w+)\), (\d+) commands "
                  r"kept, (\d+) changed \((.*)\), (\d+) alarms, (\d+) collisions or falls", out)
    assert m, out
    assert m[1] == mode
    kept, changed = int(m[2]), int(m[3])
    assert kept + changed == 30
    assert changed > 0  # full speed at the goal through crossing people: the shield steps in
    assert int(m[6]) == 0
    shown = re.findall(r"^t = +[\d.]+ s: proposed \[[^]]+\], executed \[[^]]+\] \(([^)]+)\)$",
                       out, re.M)
    assert 0 < len(shown) <= 5 and "proposed" not in shown  # the first interventions shown


def test_custom_shield_stops_the_charge_that_hits_unshielded():
    out = run_example("custom_shield.py", "--steps", "40")
    plain = re.search(r"no shield: (\d+) periods driven, 0 commands changed, a collision", out)
    mine = re.search(r"StaticFloorShield: 40 periods driven, (\d+) commands changed, "
                     r"no collision", out)
    vec = re.search(r"VecShield\(StaticFloorShield\), 2 envs: 80 steps, (\d+) commands changed, "
                    r"0 collisions or falls", out)  # a user's own shield, batched over sub-envs
    assert plain and mine and vec, out
    assert int(plain[1]) < 40 and int(mine[1]) > 0 and int(vec[1]) > 0


def test_generate_data_writes_reads_and_resumes(tmp_path):
    args = ("--out", str(tmp_path), "--episodes", "2", "--steps", "5")
    out = run_example("generate_data.py", *args)
    assert re.search(r"generated 2 episode\(s\) \(10 frames\), skipped 0 already there; 2 in "
                     r"the manifest", out), out
    assert "images (5, 128, 128, 3) uint8" in out and "floor (5, 128, 128) bool" in out
    assert re.search(r"WindowDataset: 6 windows; item images \(3, 3, 128, 128\)", out), out
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert sorted(e["file"] for e in manifest["episodes"]) == ["gs2/gs2_00000.h5",
                                                               "gs2/gs2_00001.h5"]
    again = run_example("generate_data.py", *args)  # a rerun resumes: nothing to do
    assert "generated 0 episode(s) (0 frames), skipped 2 already there" in again


def test_evaluate_shield_runs_the_grid(tmp_path):
    out = run_example("evaluate_shield.py", "--out", str(tmp_path), "--episodes", "1",
                      "--max-steps", "10")
    rows = re.findall(r"^Static (careful|reckless) +(none|floor) *: 1 episodes, \d+ goals, "
                      r"(\d+) collisions or falls, avoided (\S+), false stops", out, re.M)
    assert [(d, s) for d, s, *_ in rows] == [("careful", "none"), ("careful", "floor"),
                                              ("reckless", "none"), ("reckless", "floor")], out
    hits = {(d, s): int(n) for d, s, n, _ in rows}
    assert hits[("reckless", "none")] == 1  # the charge hits within 10 periods unshielded
    assert hits[("reckless", "floor")] <= hits[("reckless", "none")]
    results = json.loads((tmp_path / "results.json").read_text())["results"]
    assert len(results) == 4
    assert (tmp_path / "results.md").is_file() and (tmp_path / "eval_shield.png").is_file()
