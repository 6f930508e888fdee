"""`vunet-gym evaluate` end to end on a tiny generated data set with untrained weights, and its
numbers against a hand computation on the same data."""

import json
import os

import h5py
import numpy as np
import pytest
import torch

from vunet_gym.datasets.generate import GenConfig, generate
from vunet_gym.datasets.readers import balanced_targets, episode_files
from vunet_gym.evaluation.metrics import l1, ssim
from vunet_gym.evaluation.tables import evaluate
from vunet_gym.models import SNET_VARIANTS, GONetModel, VUNetModel, build_dnet_variant
from vunet_gym.models.pretrained import GONet, VUNet
from vunet_gym.provenance import shipped_weights
from vunet_gym.training.recipes import DNET_FAMILY, SNET_FAMILY, weights_file

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # 2 threads on 2 busy cores: 50x slower

GAIN = 200.0  # GONet logit per unit of mean(u) / 128: one uint8 level of mean brightness = 1.6
PER_CLASS = 6  # all 6 untraversable gs2+gs3 test frames, so a label boundary is among them


def _test_episodes(data: str, kinds: list[str]) -> list[dict[str, np.ndarray]]:
    """The test split's episodes, read straight from the HDF5 files."""
    out = []
    for path in episode_files(data, kinds, "test"):
        with h5py.File(path, "r") as f:
            out.append({k: f[k][:] for k in ("images", "twist", "odom_twist", "traversable",
                                               "collision", "fall")})
    return out


def _brightness(images: np.ndarray) -> np.ndarray:
    """mean(u) / 128 per uint8 image (..., H, W, 3)."""
    return images.astype(np.float64).mean(axis=(-3, -2, -1)) / 128


def _brightness_gonet(threshold: float) -> GONetModel:
    """A GONet with a closed-form output, p = sigmoid(GAIN * (mean(u) / 128 - threshold)) for a
    uint8 image u: the generator outputs -1 everywhere, so the residual |x - G(invG(x))| is
    x + 1 = u / 128; the classifier averages it and ignores the discriminator features."""
    model = GONetModel(4, 128)
    c = model.classifier
    with torch.no_grad():
        model.gen.out.weight.zero_()
        model.gen.out.bias.fill_(-1.0)
        c.l_img.weight.fill_(1.0 / c.l_img.in_features)
        for layer in (c.l_img, c.l_dis, c.l_fdis):
            layer.bias.zero_()
        c.l_dis.weight.zero_()
        c.l_fdis.weight.zero_()
        c.l_fl.weight.copy_(torch.tensor([[GAIN, 0.0, 0.0]]))
        c.l_fl.bias.fill_(-GAIN * threshold)
    return model


def _picks(episodes: list[dict]) -> list[tuple[int, int]]:
    labels = np.concatenate([ep["traversable"][5:] for ep in episodes])
    n = min(PER_CLASS, int(labels.sum()), int((~labels).sum()))
    return balanced_targets(episodes, n, min_t=5, seed=0)[0]


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("eval")
    data, weights = str(root / "data"), root / "weights"
    for kind in ("gs2", "gs3", "gs3-moving", "ped"):
        cfg = GenConfig(kind, data, episodes=7, steps=16, buildings=7, seed=2, depth=True)
        generate(cfg, progress=False, splits=("val", "test"))
    # the shipped (trained) SNet and DNet for "snet" and "dnet", so that the predictions depend
    # on the twists (an untrained width-4 SNet's output does not change with them at all);
    # untrained width-4 nets for the other rows
    models = {"snet": VUNet.from_pretrained(shipped_weights("snet")).model,
              "dnet": VUNet.from_pretrained(shipped_weights("vunet")).model}
    snet = SNET_VARIANTS["ed+s"].build(width=4)
    for name, variant in SNET_FAMILY.items():
        models.setdefault(name, VUNetModel(SNET_VARIANTS[variant].build(width=4), None))
    for name, variant in DNET_FAMILY.items():
        models.setdefault(name, VUNetModel(snet, build_dnet_variant(variant, width=4)))
    for name, model in models.items():
        VUNet(model).save_pretrained(weights_file(name, weights), {"test": True})
    # threshold midway between the middle two brightnesses of the gs2+gs3 targets: the real
    # frames split 50/50, so the accuracy is not a constant
    eps = _test_episodes(data, ["gs2", "gs3"])
    levels = np.sort([_brightness(eps[e]["images"][t]) for e, t in _picks(eps)])
    mid = len(levels) // 2
    threshold = float(levels[mid - 1] + levels[mid]) / 2
    GONet(_brightness_gonet(threshold)).save_pretrained(weights / "gonet.safetensors",
                                                        {"test": True})
    GONet(GONetModel(4, 128, temporal=True)).save_pretrained(weights / "gonet-t.safetensors",
                                                             {"test": True})
    return data, weights, models, threshold


@pytest.fixture(scope="module")
def results(tiny_world, tmp_path_factory):
    data, weights, _, _ = tiny_world
    out = tmp_path_factory.mktemp("tables")
    return evaluate(data, str(out), weights_dir=weights, per_class=PER_CLASS, progress=False), out


def test_evaluate_writes_every_table_and_figure(results):
    results, out = results
    assert len(results["table2"]) == 13 and len(results["table1"]) == 5
    assert "threshold_m" in results["table2"]["(a) Kinect"]
    assert set(results["future"]["gs2+gs3"]) == {1, 2, 3, 4}
    assert set(results["gonet_t_real"]) == set(results["gonet_real"]) >= {"gs2+gs3"}
    assert 0 <= results["gonet_t_real"]["gs2+gs3"] <= 1
    for name in ("tables.md", "tables.json", "fig5_static.png", "fig5_dynamic.png"):
        assert os.path.getsize(out / name) > 0
    md = (out / "tables.md").read_text()
    assert "(m) ED+S + U-net+S+M (VUNet)" in md and "GONet-t on the actual frames" in md


def _one_step(model: VUNetModel, episodes: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(predictions, truths) uint8 of every frame t >= 2: frame t from frames t-2 and t-1, the
    measured twist t-2 -> t-1 and the command t-1 -> t (the data set stores both at t-2, t-1)."""
    vunet = VUNet(model)
    preds, truths = [], []
    for ep in episodes:
        im = ep["images"]
        for t in range(2, len(im)):
            preds.append(vunet.predict(im[t - 2], im[t - 1], ep["odom_twist"][t - 2],
                                       ep["twist"][t - 1][None, None])[0, 0])
            truths.append(im[t])
    return np.stack(preds), np.stack(truths)


def test_evaluate_numbers_match_a_hand_computation(tiny_world, results):
    data, _, models, threshold = tiny_world
    results, out = results
    saved = json.loads((out / "tables.json").read_text())
    assert saved["table2"] == results["table2"] and saved["table1"] == results["table1"]
    assert saved["gonet_real"] == results["gonet_real"]
    close = {"abs": 1e-6, "rel": 0}  # per-frame vs batched inference: uint8 ties only
    # view synthesis: row (m) = "snet" SNet + "dnet" DNet, row (f) = the "snet" SNet alone,
    # Table I "ED+S" = the "dnet-ed+s" DNet behind the "snet" SNet
    rows = [("table2", "(m) ED+S + U-net+S+M (VUNet)",
             VUNetModel(models["snet"].snet, models["dnet"].dnet),
             ("gs2", "gs3", "gs3-moving", "ped")),
            ("table2", "(f) ED+S", models["snet"], ("gs2",)),
            ("table1", "ED+S", VUNetModel(models["snet"].snet, models["dnet-ed+s"].dnet),
             ("gs3",))]
    for table, label, model, kinds in rows:
        for kind in kinds:
            pred, truth = _one_step(model, _test_episodes(data, [kind]))
            row = results[table][label] if table == "table1" else results[table][label][kind]
            assert row["l1"] == pytest.approx(np.mean(l1(pred, truth)), **close), (label, kind)
            assert row["ssim"] == pytest.approx(np.mean(ssim(pred, truth)), **close), (label, kind)

    # traversability: the balanced targets scored by the closed-form GONet
    eps = _test_episodes(data, ["gs2", "gs3"])
    picks = _picks(eps)
    labels = np.array([eps[e]["traversable"][t] for e, t in picks])
    assert results["counts"]["traversability_targets"]["gs2+gs3"] == len(picks) == 2 * PER_CLASS
    # a label that changes at a pick: an off-by-one frame or label index changes the accuracy
    assert any(eps[e]["traversable"][t - 1] != eps[e]["traversable"][t] for e, t in picks)
    real = np.array([_brightness(eps[e]["images"][t]) for e, t in picks]) > threshold
    assert results["gonet_real"]["gs2+gs3"] == pytest.approx(np.mean(real == labels), abs=1e-9)
    vunet = VUNet(VUNetModel(models["snet"].snet, models["dnet"].dnet))
    for k in (1, 2, 4):  # frame t from frames t-k-1, t-k and the k commands between
        pred = np.stack([vunet.predict(eps[e]["images"][t - k - 1], eps[e]["images"][t - k],
                                       eps[e]["odom_twist"][t - k - 1],
                                       eps[e]["twist"][t - k:t][None])[0, -1] for e, t in picks])
        p = 1 / (1 + np.exp(-GAIN * (_brightness(pred) - threshold)))
        future = results["future"]["gs2+gs3"][k]
        assert future["accuracy"] == pytest.approx(np.mean((p > 0.5) == labels), abs=1e-9)
        assert future["missed_untraversable_p07"] == pytest.approx(np.mean(p[~labels] > 0.7),
                                                                   abs=1e-9)
        if k == 1:
            row = results["table2"]["(m) ED+S + U-net+S+M (VUNet)"]
            assert row["acc_gs2+gs3"] == pytest.approx(np.mean((p > 0.5) == labels), abs=1e-9)
    print("hand-checked accuracies: real", np.mean(real == labels), "future",
          {k: v["accuracy"] for k, v in results["future"]["gs2+gs3"].items()})


def test_future_map_iou_every_way_on_generated_data(tiny_world):
    """Each way's per-step IoU on the tiny data set with the shipped FloorNets and VUNet; k = 0
    against a direct computation on the same frames."""
    from vunet_gym.envs.lens import fisheye_directions
    from vunet_gym.evaluation.floor_maps import future_map_iou
    from vunet_gym.evaluation.tables import format_tables
    from vunet_gym.models.pretrained import FloorNet

    data = tiny_world[0]
    floornet = FloorNet.from_pretrained(shipped_weights("floornet"), precision="fp32")
    future = FloorNet.from_pretrained(shipped_weights("floornet-future"), precision="fp32")
    vunet = VUNet.from_pretrained(shipped_weights("vunet"), precision="fp32")
    r = future_map_iou(data, vunet, floornet, ("gs2",), future, progress=False)
    assert set(r) == {"frames", "real", "vunet", "grid", "warp", "future"}
    for way in ("vunet", "grid", "warp", "future"):
        assert len(r[way]) == 4 and all(0.0 <= x <= 1.0 for x in r[way]), way
    lens = fisheye_directions(128)[1]
    inter = union = frames = 0
    for path in episode_files(data, ["gs2"], "test"):
        with h5py.File(path, "r") as f:
            images, floor = f["images"][:], f["floor"][:]
        starts = list(range(1, len(images) - 4, 5))
        frames += len(starts)
        pred = (floornet.floor(images[starts]) > 0.5) & lens
        inter += (pred & floor[starts] & lens).sum()
        union += (pred | (floor[starts] & lens)).sum()
    assert r["frames"] == frames > 0
    assert r["real"] == pytest.approx(inter / union, abs=1e-6)
    assert f"| gs2 | {frames} | grid |" in format_tables(
        {"table1": {}, "table2": {}, "future": {}, "gonet_real": {}, "counts": {},
         "floornet_real": {"gs2": 0.5}, "floornet_future": {"gs2": {1: 0.5}},
         "floor_map_iou": {"gs2": r}})
