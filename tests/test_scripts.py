"""The reproducible pipelines in scripts/: what they call, in which order, and that they fail
loudly.

``vunet-gym`` is replaced on PATH by a stub that records its arguments and fails for the model
named in ``FAIL_ON``, so the scripts' control flow is tested without training anything; every
recorded call is parsed by the real CLI and checked against the card of the weights it
publishes."""

import json
import os
import subprocess
from pathlib import Path

from vunet_gym.cli.main import build_parser
from vunet_gym.models.pretrained import DEFAULT_WIDTH
from vunet_gym.training.recipes import CLASSIFIER_EPOCHS, WIDTHS, weights_file

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts"
STUB = """#!/usr/bin/env bash
echo "$@" >> "$CALLS"
if [[ -n "${FAIL_ON:-}" && " $* " == *" $FAIL_ON "* ]]; then echo "stub: $FAIL_ON fails"; exit 3; fi
"""


def _run(tmp_path: Path, fail_on: str = "") -> subprocess.CompletedProcess:
    stub_dir = tmp_path / "bin"
    stub_dir.mkdir(exist_ok=True)
    (stub_dir / "vunet-gym").write_text(STUB)
    (stub_dir / "vunet-gym").chmod(0o755)
    for data in ("data", "data_x3", "data_varied"):
        (tmp_path / data).mkdir(exist_ok=True)
        (tmp_path / data / "manifest.json").write_text("{}")
    env = {**os.environ, "PATH": f"{stub_dir}:{os.environ['PATH']}",
           "CALLS": str(tmp_path / "calls.txt"), "FAIL_ON": fail_on}
    env.pop("RUNS", None)
    return subprocess.run(["bash", str(SCRIPTS / "train_weights.sh"), "data"], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=60)


def test_train_weights_publishes_every_shipped_model_after_what_it_builds_on(tmp_path):
    """The calls publish exactly the shipped weights files (a shipped model without a recipe, or
    a recipe for a model that does not ship, fails), each after the weights it trains on: the
    DNets on ``snet``'s, FloorNet on ``dnet``'s predictions; ``runs/`` is created."""
    done = _run(tmp_path)
    assert done.returncode == 0, done.stderr
    calls = [c.split() for c in (tmp_path / "calls.txt").read_text().splitlines()]
    trained = [c[1] for c in calls]
    assert all(c[0] == "train" and "--publish" in c and "--runs runs" in " ".join(c)
               for c in calls)
    shipped = sorted(p.name for p in (ROOT / "vunet_gym" / "weights").glob("*.safetensors"))
    assert sorted({weights_file(name).name for name in trained}) == shipped
    again = [c for c in calls if "--init-from" in c]  # fine-tunes of a net published before
    assert sorted(c[1] for c in again) == ["floornet-future", "floornet-future-wide"]
    for c in again:
        first = trained.index(c[1])
        assert calls[first] is not c and "--init-from" not in calls[first]
        assert Path(c[c.index("--init-from") + 1]).resolve() == weights_file(c[1]).resolve()
        assert c[c.index("--data") + 1] == "data_varied"
    assert len(trained) == len(set(trained)) + len(again)  # the others once
    for base, later in (("snet", ("dnet", "dnet-ed+s+m", "dnet-unet+s", "dnet-ed+s")),
                        ("dnet", ("floornet",))):
        assert all(trained.index(base) < trained.index(name) for name in later), trained
    assert (tmp_path / "runs" / "lane_a.log").is_file()  # runs/ is created, not assumed


def test_train_weights_trains_each_model_as_its_shipped_card_says(tmp_path):
    """Each call's settings (with the CLI's defaults filled in) are the hyperparameters and
    width recorded in the card of the weights it publishes, so the script reproduces them."""
    assert _run(tmp_path).returncode == 0
    calls = [build_parser().parse_args(c.split())
             for c in (tmp_path / "calls.txt").read_text().splitlines()]
    for i, args in enumerate(calls):
        if any(later.name == args.name for later in calls[i + 1:]):
            continue  # a net fine-tuned later: its card is the fine-tune's (init_from names it)
        card = json.loads(weights_file(args.name).with_suffix(".json").read_text())
        hyper, config = card["hyper"], card["config"]
        # gonet's card holds its classifier's epochs (recipes.train_model)
        epochs = CLASSIFIER_EPOCHS * args.epochs if args.name == "gonet" else args.epochs
        ran = {"epochs": epochs, "gan_epochs": args.gan_epochs, "batch_size": args.batch_size,
               "lr": args.lr, "max_steps_per_epoch": args.max_steps, "seed": args.seed}
        assert ran == {k: hyper.get(k) for k in ran}, args.name
        if args.name.startswith("floornet"):
            assert hyper["bf16"] is False and args.fp32, args.name
        if args.init_from:
            assert card["init_from"]["file"] == weights_file(args.name).name, args.name
        # a VUNet card holds its SNet's and DNet's configs (DNet None for the SNet family)
        nets = [c for c in config.values() if c] if "snet" in config else [config]
        widths = [net["width"] for net in nets]
        expected = args.width or WIDTHS.get(args.name, DEFAULT_WIDTH)
        assert set(widths) == {expected}, args.name


def test_train_weights_fails_loudly_when_a_training_fails(tmp_path):
    done = _run(tmp_path, fail_on="gonet")
    assert done.returncode != 0
    assert "lane_b failed" in done.stderr and "stub: gonet fails" in done.stderr
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert not any(c.split()[1] == "ed" for c in calls)  # lane b stopped at its failure
    assert any(c.split()[1] == "dnet-ed+s" for c in calls)  # lane a finished


def test_train_weights_says_what_to_run_without_data(tmp_path):
    done = subprocess.run(["bash", str(SCRIPTS / "train_weights.sh"), "missing"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode != 0 and "make_data.sh" in done.stderr


def test_train_rl_runs_every_method_and_seed_then_compares(tmp_path):
    stub_dir = tmp_path / "bin"
    stub_dir.mkdir()
    (stub_dir / "vunet-gym").write_text(STUB)
    (stub_dir / "vunet-gym").chmod(0o755)
    env = {**os.environ, "PATH": f"{stub_dir}:{os.environ['PATH']}",
           "CALLS": str(tmp_path / "calls.txt"), "FAIL_ON": "", "SEEDS": "0 1"}
    done = subprocess.run(["bash", str(SCRIPTS / "train_rl.sh"), "rl"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    calls = [c.split() for c in (tmp_path / "calls.txt").read_text().splitlines()]
    runs = sorted((c[c.index("--shield") + 1], "--lagrangian" in c,
                   "--intervention-penalty" in c, "--stop-turn" in c, c[c.index("--seed") + 1])
                  for c in calls if "--seed" in c)
    assert runs == [("floor", False, False, False, "0"), ("floor", False, False, False, "1"),
                    ("floor", False, False, True, "0"), ("floor", False, False, True, "1"),
                    ("floor", False, True, False, "0"), ("none", False, False, False, "0"),
                    ("none", False, False, False, "1"), ("none", True, False, False, "0"),
                    ("none", True, False, False, "1"), ("oracle", False, False, False, "0")]
    assert calls[-1] == ["train-rl", "--compare", "--out", "rl"]
    assert all("--out" in c and c[c.index("--out") + 1] == "rl" for c in calls)


def test_interrupting_a_pipeline_stops_its_lanes(tmp_path):
    """A TERM to train_rl.sh stops the trainings its lanes run, so a rerun never races one."""
    import signal
    import time

    stub_dir = tmp_path / "bin"
    stub_dir.mkdir()
    (stub_dir / "vunet-gym").write_text('#!/usr/bin/env bash\necho $$ >> "$PIDS"\nsleep 60\n')
    (stub_dir / "vunet-gym").chmod(0o755)
    pids = tmp_path / "pids.txt"
    env = {**os.environ, "PATH": f"{stub_dir}:{os.environ['PATH']}", "PIDS": str(pids)}
    script = subprocess.Popen(["bash", str(SCRIPTS / "train_rl.sh"), "rl"], cwd=tmp_path, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 20
    while (not pids.exists() or len(pids.read_text().split()) < 2) and time.monotonic() < deadline:
        time.sleep(0.1)
    running = [int(p) for p in pids.read_text().split()]
    assert len(running) == 2  # one training per lane
    script.send_signal(signal.SIGTERM)
    assert script.wait(timeout=20) != 0
    time.sleep(0.5)
    for pid in running:  # gone, or a zombie nobody has reaped yet
        status = Path(f"/proc/{pid}/status")
        state = status.read_text().split("State:")[1].split()[0] if status.exists() else "gone"
        assert state in ("gone", "Z"), f"training {pid} outlived its pipeline ({state})"
