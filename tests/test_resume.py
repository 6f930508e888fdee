"""Resuming long jobs: a rerun with other settings is refused and names them (or starts afresh
when asked); ``vunet-gym train`` writes a run folder, never the shipped weights, by default."""

from pathlib import Path

import pytest
import torch
from torch.utils.data import Dataset

from vunet_gym.cli import main
from vunet_gym.datasets.generate import GenConfig, generate, read_episode_attrs
from vunet_gym.models.snet import SNet
from vunet_gym.provenance import WEIGHTS_DIR, weights_digest
from vunet_gym.training.loops import SNetTrainConfig, train_snet

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class Windows(Dataset):
    """Random pairs of 32 px frames with twists (SNet's windows of K = 2)."""

    def __init__(self, n: int) -> None:
        g = torch.Generator().manual_seed(n)
        self.images = torch.rand(n, 2, 3, 32, 32, generator=g) * 2 - 1
        self.twists = torch.rand(n, 2, 2, generator=g) - 0.5

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"images": self.images[i], "twists": self.twists[i],
                "traversable": torch.ones(2, dtype=torch.bool)}


def _run(out: Path, **overrides) -> None:
    config = SNetTrainConfig(**({"out_dir": out, "epochs": 1, "batch_size": 4, "lr": 1e-3,
                                 "max_steps_per_epoch": 1, "progress": False,
                                 "grid_warmup_steps": 0, "identity": {"data": "a"}}
                                | overrides))
    torch.manual_seed(0)
    train_snet(SNet(4, 32), Windows(8), Windows(4), config)


def test_training_resume_refuses_other_settings_and_restarts_when_asked(tmp_path):
    _run(tmp_path)
    _run(tmp_path, epochs=2)  # more epochs extend the run
    with pytest.raises(ValueError, match=r"lr: 0\.001 there, 0\.0001 now"):
        _run(tmp_path, epochs=3, lr=1e-4)
    with pytest.raises(ValueError, match=r"identity: \{'data': 'a'\} there"):
        _run(tmp_path, epochs=3, identity={"data": "b"})
    _run(tmp_path, epochs=1, lr=1e-4, resume=False)  # afresh: its checkpoint is the new one
    ckpt = torch.load(tmp_path / "snet.ckpt.pt", weights_only=True)
    assert ckpt["epoch"] == 1 and ckpt["settings"]["lr"] == 1e-4


def test_generate_resume_refuses_other_steps_unless_overwrite(tmp_path):
    cfg = GenConfig("gs2", str(tmp_path), episodes=2, steps=5, buildings=3)
    generate(cfg, progress=False)
    assert generate(cfg, progress=False)["generated"] == 0  # same settings: all skipped
    longer = GenConfig("gs2", str(tmp_path), episodes=2, steps=6, buildings=3)
    with pytest.raises(ValueError, match="steps 5 there, 6 now"):
        generate(longer, progress=False)
    with pytest.raises(ValueError, match="buildings 3 there, 4 now"):
        generate(GenConfig("gs2", str(tmp_path), episodes=2, steps=5, buildings=4),
                 progress=False)
    assert generate(longer, progress=False, overwrite=True)["generated"] == 2
    attrs = read_episode_attrs(str(tmp_path / "gs2" / "gs2_00000.h5"))
    assert (attrs["steps"], attrs["buildings"]) == (6, 3)


@pytest.fixture(scope="module")
def tiny_gs2(tmp_path_factory) -> str:
    data = str(tmp_path_factory.mktemp("data"))
    generate(GenConfig("gs2", data, episodes=5, steps=6, buildings=5), progress=False,
             splits=("train", "val"))
    return data


def test_train_writes_the_run_folder_not_the_shipped_weights(tiny_gs2, tmp_path, monkeypatch,
                                                             capsys):
    monkeypatch.chdir(tmp_path)
    shipped = weights_digest(WEIGHTS_DIR / "snet.safetensors")
    tiny = ["--data", tiny_gs2, "--epochs", "1", "--max-steps", "1", "--batch-size", "4",
            "--width", "4", "--fp32"]
    assert main(["train", "snet", *tiny]) == 0
    assert (tmp_path / "runs" / "weights" / "snet.safetensors").is_file()
    assert weights_digest(WEIGHTS_DIR / "snet.safetensors") == shipped
    assert main(["train", "snet", *tiny, "--lr", "1e-3"]) == 2  # resumed with another lr
    assert "lr: 0.0001 there, 0.001 now" in capsys.readouterr().err
    assert main(["train", "dnet", *tiny, "--runs", "other"]) == 2  # no snet in other/weights
    assert "train snet first" in capsys.readouterr().err


def test_train_publish_and_weights_dir_are_exclusive(tmp_path):
    with pytest.raises(SystemExit, match="not both"):
        main(["train", "snet", "--publish", "--weights-dir", str(tmp_path)])
