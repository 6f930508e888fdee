"""Ray generation (same bytes as a local run; a killed run resumes), eval-shield cells shared
between backends, and torchrun data-parallel training (same gradients as one process on the
same global batch; resumes at another world size). Marked ``distributed``: needs
``pip install -e ".[distributed]"``, run with ``pytest -m distributed``. Run as a script
(``torchrun ... test_distributed.py OUT EPOCHS``) this file is the tiny training job the tests
launch."""

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.distributed

GEN = dict(episodes=3, steps=8, buildings=4)


def _digests(folder: Path) -> dict[str, str]:
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(folder.glob("*.h5"))}


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory):
    from vunet_gym.datasets.generate import GenConfig, generate

    out = tmp_path_factory.mktemp("local")
    generate(GenConfig("gs2", str(out), **(GEN | {"episodes": 6})), progress=False)
    return _digests(out / "gs2")


def test_ray_generation_writes_the_local_runs_bytes(tmp_path, local_reference):
    pytest.importorskip("ray")
    from vunet_gym.datasets.generate import GenConfig, generate

    s = generate(GenConfig("gs2", str(tmp_path), **GEN), workers=2, progress=False,
                 backend="ray")
    assert s["generated"] == 3 and s["backend"] == "ray" and s["workers"] == 2
    ray_files = _digests(tmp_path / "gs2")
    assert ray_files == {k: local_reference[k] for k in sorted(local_reference)[:3]}


def test_a_killed_ray_run_resumes_with_nothing_lost(tmp_path, local_reference):
    pytest.importorskip("ray")
    from vunet_gym.datasets.generate import GenConfig, generate, read_episode_attrs

    args = ["gs2", "--out", str(tmp_path), "--episodes", "6", "--steps", "8", "--buildings",
            "4", "--backend", "ray", "--workers", "2"]
    cli = [sys.executable, "-m", "vunet_gym.cli", "generate", *args]
    run = subprocess.Popen(cli, start_new_session=True, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    folder = tmp_path / "gs2"
    try:
        deadline = time.time() + 120
        while not list(folder.glob("gs2_*.h5")) and time.time() < deadline:
            time.sleep(0.2)
        run.kill()  # SIGKILL the driver mid-way
        run.wait()
    finally:
        try:  # the Ray processes it started (some outlive a killed driver)
            os.killpg(run.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    done = list(folder.glob("gs2_*.h5"))
    assert 1 <= len(done) < 6, "the run was not killed mid-way"
    for f in done:
        read_episode_attrs(str(f))  # whole files only
    s = generate(GenConfig("gs2", str(tmp_path), **(GEN | {"episodes": 6})), workers=2,
                 progress=False, backend="ray")
    assert s["skipped"] >= len(done) and s["total_episodes"] == 6
    assert _digests(folder) == local_reference


def test_eval_shield_cells_made_on_ray_are_reused_locally(tmp_path):
    pytest.importorskip("ray")
    from vunet_gym.evaluation.closed_loop import EvalConfig, run_eval

    cfg = EvalConfig(out=str(tmp_path), scenarios=("Static",), drivers=("careful", "reckless"),
                     shields=("none",), episodes=1, max_steps=8)
    on_ray = run_eval(cfg, workers=2, backend="ray")["results"]
    cells = {f: f.read_bytes() for f in (tmp_path / "cells").glob("*.json")}
    assert len(cells) == 2
    assert run_eval(cfg)["results"] == on_ray  # local: nothing left to run
    assert {f: f.read_bytes() for f in (tmp_path / "cells").glob("*.json")} == cells


def _tiny_job(out: Path, epochs: int) -> None:
    """Train a tiny MLP (no BatchNorm) through the shared loop, batch 8 of 24 items, SGD;
    rank 0 saves every step's averaged gradients and the final parameters."""
    from torch import nn
    from torch.utils.data import Dataset

    from vunet_gym.training import distributed
    from vunet_gym.training.loops import TrainConfig, _run, _Stage

    class Items(Dataset):
        def __init__(self) -> None:
            g = torch.Generator().manual_seed(0)
            self.x, self.y = torch.randn(24, 4, generator=g), torch.randn(24, 2, generator=g)

        def __len__(self) -> int:
            return 24

        def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
            return {"x": self.x[i], "y": self.y[i]}

    with distributed.session():
        torch.manual_seed(1)
        net = nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 2))
        opt = torch.optim.SGD(net.parameters(), lr=0.1)
        grads = []

        def step(batch, gen, index):
            loss = nn.functional.mse_loss(net(batch["x"]), batch["y"])
            opt.zero_grad()
            loss.backward()
            opt.step()  # the gradients are averaged over the ranks first
            grads.append([p.grad.clone() for p in net.parameters()])
            return {"mse": float(loss)}

        config = TrainConfig(out_dir=out, epochs=epochs, batch_size=8, progress=False)
        _run(_Stage("tiny", {"net": net}, {"net": opt}, step, None, epochs), Items(), config)
        if distributed.is_main():
            torch.save({"grads": grads, "params": net.state_dict(),
                        "world_size": distributed.world_size()}, out / "result.pt")


def _train(out: Path, epochs: int, processes: int) -> dict:
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone",
                f"--nproc-per-node={processes}"]
    cmd = (torchrun if processes > 1 else [sys.executable]) + [__file__, str(out), str(epochs)]
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    subprocess.run(cmd, check=True, timeout=180, env=env, capture_output=True)
    return torch.load(out / "result.pt", weights_only=True)


def test_two_gloo_processes_take_one_processs_steps(tmp_path):
    single = _train(tmp_path / "one", 2, 1)
    double = _train(tmp_path / "two", 2, 2)
    assert single["world_size"] == 1 and double["world_size"] == 2
    assert len(double["grads"]) == len(single["grads"]) == 6
    for g1, g2 in zip(single["grads"], double["grads"], strict=True):
        for a, b in zip(g1, g2, strict=True):
            torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-7)
    for k, v in single["params"].items():
        torch.testing.assert_close(double["params"][k], v, rtol=1e-5, atol=1e-7)
    # the 2-process checkpoint after epoch 1 resumes in one process, ending where it would
    resumed = tmp_path / "resumed"
    _train(resumed, 1, 2)
    (resumed / "result.pt").unlink()
    again = _train(resumed, 2, 1)
    for k, v in single["params"].items():
        torch.testing.assert_close(again["params"][k], v, rtol=1e-5, atol=1e-7)


if __name__ == "__main__":
    _tiny_job(Path(sys.argv[1]), int(sys.argv[2]))
