"""Training loops on a tiny in-memory data set with the data-set contract (tiny, seeded)."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from vunet_gym.models import DNet, GONetModel, SNet
from vunet_gym.training.loops import (
    DNetTrainConfig,
    GONetTrainConfig,
    SNetTrainConfig,
    train_dnet,
    train_gonet,
    train_gonet_classifier,
    train_snet,
)

SIZE = 32


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class PanningWindows(Dataset):
    """Windows of K frames of a smooth random texture panning ``shift`` px per frame.

    Item i is generated from seed (seed, i): twist [0, omega] with omega = +1 (content moves
    left by ``shift`` px per frame) or -1 (right); traversable = the window's first frame is
    brighter than average. Same contract as the real data sets.
    """

    def __init__(self, n: int, k: int = 3, shift: int = 2, seed: int = 0) -> None:
        self.n, self.k, self.shift, self.seed = n, k, shift, seed

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        g = torch.Generator().manual_seed(self.seed * 100_003 + i)
        margin = self.shift * self.k
        width = SIZE + 2 * margin
        coarse = torch.rand(1, 3, SIZE // 8 + 2, width // 8 + 2, generator=g) * 2 - 1
        texture = F.interpolate(coarse, size=(SIZE + 8, width + 8), mode="bicubic",
                                align_corners=False)[0, :, 4:-4, 4:-4].clamp(-1, 1)
        omega = 1.0 if torch.rand(1, generator=g) < 0.5 else -1.0
        starts = [margin + int(omega) * self.shift * j for j in range(self.k)]
        images = torch.stack([texture[:, :, s:s + SIZE] for s in starts])
        twists = torch.tensor([[0.0, omega]] * self.k)
        traversable = torch.full((self.k,), bool(images[0].mean() > 0))
        return {"images": images, "twists": twists, "traversable": traversable}


def _val_l1(model: SNet, data: PanningWindows, flip_omega: bool = False) -> float:
    batch = [data[i] for i in range(len(data))]
    images = torch.stack([b["images"] for b in batch])
    twists = torch.stack([b["twists"] for b in batch])
    src, tw, tgt = images[:, :-1].flatten(0, 1), twists[:, :-1].flatten(0, 1), images[:, 1:]
    tgt = tgt.flatten(0, 1)
    if flip_omega:
        tw = tw * torch.tensor([1.0, -1.0])
    with torch.no_grad():
        return float((model.eval()(src, tw) - tgt).abs().mean() / 2)


def test_tiny_snet_learns_a_known_shift_from_the_twist(tmp_path):
    torch.manual_seed(0)
    train, val = PanningWindows(800, seed=1), PanningWindows(32, seed=2)
    model = SNet(8, SIZE)
    config = SNetTrainConfig(out_dir=tmp_path, epochs=3, batch_size=8, lr=1e-3,
                             progress=False)
    result = train_snet(model, train, val, config)
    identity = float(torch.stack([(val[i]["images"][1] - val[i]["images"][0]).abs().mean() / 2
                                  for i in range(len(val))]).mean())
    learned = _val_l1(model, val)
    assert result.steps == 300 and len(result.history) == 3
    assert result.best_val == pytest.approx(learned, rel=1e-4)
    assert learned < 0.5 * identity  # far below "predict no motion"
    assert _val_l1(model, val, flip_omega=True) > 3 * learned  # the twist decides the shift


def _tiny_snet_run(out_dir, epochs: int) -> tuple[SNet, object]:
    torch.manual_seed(0)
    model = SNet(4, SIZE)
    config = SNetTrainConfig(out_dir=out_dir, epochs=epochs, batch_size=4, lr=1e-3,
                             max_steps_per_epoch=3, progress=False)
    return model, train_snet(model, PanningWindows(24), PanningWindows(4, seed=5), config)


def test_resume_continues_after_the_last_finished_epoch(tmp_path):
    straight, straight_result = _tiny_snet_run(tmp_path / "straight", epochs=2)
    _tiny_snet_run(tmp_path / "resumed", epochs=1)  # "killed" after epoch 1
    ckpt = torch.load(tmp_path / "resumed" / "snet.ckpt.pt", weights_only=True)
    assert ckpt["epoch"] == 1 and ckpt["global_step"] == 3
    resumed, resumed_result = _tiny_snet_run(tmp_path / "resumed", epochs=2)
    assert len(resumed_result.history) == 2 and resumed_result.steps == 6
    assert resumed_result.history == straight_result.history
    for a, b in zip(straight.state_dict().values(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert list((tmp_path / "resumed" / "tb" / "snet").glob("events.out.tfevents.*"))
    assert not list((tmp_path / "resumed").glob("*.tmp"))


@pytest.mark.parametrize("options", [{"gan_weight": 0.01}, {"bf16": True}])
def test_snet_gan_variant_and_bf16_run(tmp_path, options):
    torch.manual_seed(0)
    model = SNet(4, SIZE, skips=True, sampling=False)
    config = SNetTrainConfig(out_dir=tmp_path, epochs=1, batch_size=4, max_steps_per_epoch=2,
                             progress=False, **options)
    result = train_snet(model, PanningWindows(8), PanningWindows(4, seed=5), config)
    row = result.history[0]
    assert torch.isfinite(torch.tensor(list(row.values()))).all()
    assert ("d_loss" in row) == ("gan_weight" in options)


def test_dnet_trains_on_frames_through_a_frozen_snet(tmp_path):
    torch.manual_seed(0)
    snet, dnet = SNet(4, SIZE).eval(), DNet(4, SIZE)
    before = [p.clone() for p in snet.parameters()]
    config = DNetTrainConfig(out_dir=tmp_path, epochs=2, batch_size=4, max_steps_per_epoch=2,
                             flip=True, progress=False)
    result = train_dnet(dnet, snet, PanningWindows(8, k=4), PanningWindows(4, k=3, seed=5),
                        config)
    assert len(result.history) == 2 and result.best_val is not None
    assert all(torch.equal(a, b) for a, b in zip(before, snet.parameters(), strict=True))
    raw = train_dnet(DNet(4, SIZE), None, PanningWindows(8), PanningWindows(4, seed=5),
                     dataclasses.replace(config, out_dir=tmp_path / "raw", epochs=1))
    assert raw.steps == 2


def _states(model: GONetModel) -> dict[str, dict[str, torch.Tensor]]:
    """Copies of each sub-net's state (parameters and BatchNorm statistics)."""
    return {name: {k: v.clone() for k, v in getattr(model, name).state_dict().items()}
            for name in ("gen", "invg", "dis", "classifier")}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _with(model: GONetModel, **states) -> GONetModel:
    """A copy of ``model`` (eval mode) with the given sub-nets' states."""
    out = copy.deepcopy(model).eval()
    for name, state in states.items():
        getattr(out, name).load_state_dict(state)
    return out


@torch.no_grad()
def _invg_loss(model: GONetModel, data: PanningWindows, lam: float) -> float:
    """The inverse generator's documented loss, (1 - lam) |x - G(E(x))| + lam |D_f(x) -
    D_f(G(E(x)))|, averaged over the traversable frames of ``data``."""
    frames = torch.cat([data[i]["images"][data[i]["traversable"]] for i in range(len(data))])
    regen = model.gen(model.invg(frames))
    real, fake = model.dis.features(frames), model.dis.features(regen)
    pixel = (frames - regen).abs().mean(dim=(1, 2, 3))
    return float(((1 - lam) * pixel + lam * (real - fake).abs().mean(dim=(1, 2, 3))).mean())


@torch.no_grad()
def _mse(model: GONetModel, data: PanningWindows) -> float:
    """Mean (p - traversable)^2 over every frame of ``data``'s windows (GONet-t: the LSTM runs
    over each window from a fresh state)."""
    errors = []
    for i in range(len(data)):
        item, state = data[i], None
        for t in range(len(item["images"])):
            p, state = model(item["images"][t:t + 1], state)
            errors.append(float((p[0] - float(item["traversable"][t])) ** 2))
    return float(np.mean(errors))


@pytest.mark.parametrize("temporal", [False, True])
def test_gonet_three_stages(tmp_path, temporal):
    torch.manual_seed(0)
    model = GONetModel(4, SIZE, temporal=temporal)
    # Two GAN steps leave G's BatchNorm running statistics (momentum 0.1) near their initial
    # values, and G in eval mode then outputs ~3e-4 whatever z is: no inverse generator could
    # lower its loss. Momentum 1 (statistics of the last batch) and a 20x output layer give G a
    # range E can use (mean spread of G(z) over z: 0.55 in [-1, 1] units).
    for bn in (*model.gen.modules(), *model.dis.modules()):
        if isinstance(bn, torch.nn.modules.batchnorm._BatchNorm):
            bn.momentum = 1.0
    with torch.no_grad():
        model.gen.out.weight.mul_(20.0)
    initial = _states(model)
    config = GONetTrainConfig(out_dir=tmp_path, gan_epochs=1, invg_epochs=3, epochs=3,
                              patience=3, batch_size=8, max_steps_per_epoch=2, lr=3e-3,
                              classifier_lr=3e-3, progress=False)
    data = PanningWindows(16, k=2)
    labelled = PanningWindows(16, k=2, seed=3)
    results = train_gonet(model, data, PanningWindows(8, k=2, seed=5), labelled,
                          PanningWindows(8, k=2, seed=6), config)
    final = _states(model)
    assert list(results) == ["gonet_gan", "gonet_invg", "gonet_classifier"]
    assert results["gonet_gan"].best_val is None and results["gonet_invg"].best_val is not None
    assert 1 <= len(results["gonet_classifier"].history) <= 3
    ckpt = {name: torch.load(tmp_path / f"{name}.ckpt.pt", weights_only=True)
            for name in results}
    # 1. the GAN stage changed every parameter of G and D
    after_gan = ckpt["gonet_gan"]["modules"]
    for name in ("gen", "dis"):
        params = {n for n, _ in getattr(model, name).named_parameters()}
        assert {n for n in params if not torch.equal(after_gan[name][n], initial[name][n])} \
            == params, name
    # 2. and 3. leave G and D bit-identical (parameters and BatchNorm statistics)
    assert _same(final["gen"], after_gan["gen"]) and _same(final["dis"], after_gan["dis"])
    # 2. E lowers its own loss on its training frames, computed here from its definition with
    # the G and D above: measured 0.624 -> 0.589 (core and GONet-t alike); bound: a drop > 0.01
    after_invg = ckpt["gonet_invg"]["best_state"]["invg"]
    before = _invg_loss(_with(model, invg=initial["invg"]), data, config.invg_lambda)
    after = _invg_loss(_with(model, invg=after_invg), data, config.invg_lambda)
    assert after < before - 0.01, (before, after)
    # 3. the classifier stage leaves E bit-identical and lowers the classifier's MSE on its
    # training windows: measured 0.254 -> 0.219 (core), 0.250 -> 0.240 (GONet-t); bound 0.003
    assert _same(final["invg"], after_invg)
    mse_before = _mse(_with(model, classifier=initial["classifier"]), labelled)
    mse_after = _mse(model.eval(), labelled)
    assert mse_after < mse_before - 0.003, (mse_before, mse_after)
    with torch.no_grad():
        p, _ = model.eval()(data[0]["images"])
    assert ((p > 0) & (p < 1)).all()
    assert all(p.requires_grad for p in model.parameters())


def test_gonet_t_classifier_alone_leaves_the_shared_nets_untouched(tmp_path):
    torch.manual_seed(0)
    model = GONetModel(4, SIZE, temporal=True)
    shared = {k: v.clone() for k, v in model.state_dict().items()
              if not k.startswith("classifier.")}
    before = [p.clone() for p in model.classifier.parameters()]
    config = GONetTrainConfig(out_dir=tmp_path, epochs=2, batch_size=4, max_steps_per_epoch=3,
                              classifier_lr=1e-3, progress=False)
    result = train_gonet_classifier(model, PanningWindows(12, k=4), PanningWindows(4, k=4,
                                                                                   seed=7),
                                    config)
    assert len(result.history) == 2 and result.steps == 6 and result.best_val is not None
    assert (tmp_path / "gonet_classifier.ckpt.pt").is_file()
    after = model.state_dict()
    assert all(torch.equal(after[k], v) for k, v in shared.items())
    assert any(not torch.equal(a, b) for a, b in zip(before, model.classifier.parameters(),
                                                     strict=True))


def test_train_model_gonet_on_generated_data(tmp_path):
    """``vunet-gym train gonet`` end to end on a tiny generated data set: real HDF5 episodes,
    the GAN stage with its own epoch count, shipped-format weights and card."""
    from vunet_gym.datasets.generate import GenConfig, generate
    from vunet_gym.models.pretrained import GONet
    from vunet_gym.training.recipes import train_model

    data = str(tmp_path / "data")
    with pytest.raises(ValueError, match="gan_epochs applies to gonet only"):
        train_model("gonet-t", data, gan_epochs=2)
    with pytest.raises(ValueError, match="transplant applies to floornet"):
        train_model("gonet", data, transplant=0.5)
    for kind in ("gs2", "gs3"):
        generate(GenConfig(kind, data, episodes=7, steps=12, buildings=7, seed=2),
                 progress=False, splits=("train", "val"))
    card = train_model("gonet", data, runs=str(tmp_path / "runs"), weights_dir=tmp_path / "w",
                       width=4, epochs=1, gan_epochs=2, batch_size=4, max_steps_per_epoch=1,
                       lr=1e-3, progress=False)
    stages = card["training"]
    assert (stages["gonet_gan"]["epochs"], stages["gonet_invg"]["epochs"]) == (2, 1)
    assert card["hyper"]["gan_epochs"] == 2 and card["data"]["kinds"] == ["gs2", "gs3"]
    p = GONet.from_pretrained(card["weights"]).traversability(
        np.zeros((2, 128, 128, 3), np.uint8))
    assert p.shape == (2,) and ((p >= 0) & (p <= 1)).all()
