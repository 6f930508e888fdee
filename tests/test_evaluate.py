"""`vunet-gym evaluate` end to end on a tiny generated data set with untrained weights."""

import json
import os

import pytest
import torch

from vunet_gym.datasets.generate import GenConfig, generate
from vunet_gym.evaluation.tables import evaluate
from vunet_gym.models import SNET_VARIANTS, GONetModel, VUNetModel, build_dnet_variant
from vunet_gym.models.pretrained import GONet, VUNet
from vunet_gym.training.recipes import DNET_FAMILY, SNET_FAMILY, weights_file


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("eval")
    data, weights = str(root / "data"), root / "weights"
    for kind in ("gs2", "gs3", "gs3-moving", "ped"):
        cfg = GenConfig(kind, data, episodes=7, steps=16, buildings=7, seed=2, depth=True)
        generate(cfg, progress=False, splits=("val", "test"))
    snet = SNET_VARIANTS["ed+s"].build(width=4)
    for name, variant in SNET_FAMILY.items():
        model = VUNetModel(SNET_VARIANTS[variant].build(width=4), None)
        VUNet(model).save_pretrained(weights_file(name, weights), {"test": True})
    for name, variant in DNET_FAMILY.items():
        model = VUNetModel(snet, build_dnet_variant(variant, width=4))
        VUNet(model).save_pretrained(weights_file(name, weights), {"test": True})
    GONet(GONetModel(4, 128)).save_pretrained(weights / "gonet.safetensors", {"test": True})
    GONet(GONetModel(4, 128, temporal=True)).save_pretrained(weights / "gonet-t.safetensors",
                                                             {"test": True})
    return data, weights


def test_evaluate_writes_every_table_and_figure(tiny_world, tmp_path):
    data, weights = tiny_world
    results = evaluate(data, str(tmp_path), weights_dir=weights, per_class=3, progress=False)
    assert len(results["table2"]) == 13 and len(results["table1"]) == 5
    vunet = results["table2"]["(m) ED+S + U-net+S+M (VUNet)"]
    for kind in ("gs2", "gs3", "gs3-moving"):
        assert 0 <= vunet[kind]["l1"] <= 1 and -1 <= vunet[kind]["ssim"] <= 1
    assert 0 <= vunet["acc_gs2+gs3"] <= 1
    assert "threshold_m" in results["table2"]["(a) Kinect"]
    assert set(results["future"]["gs2+gs3"]) == {1, 2, 3, 4}
    assert set(results["gonet_t_real"]) == set(results["gonet_real"]) >= {"gs2+gs3"}
    assert 0 <= results["gonet_t_real"]["gs2+gs3"] <= 1
    for name in ("tables.md", "tables.json", "fig5_static.png", "fig5_dynamic.png"):
        assert os.path.getsize(tmp_path / name) > 0
    assert json.load(open(tmp_path / "tables.json"))["table1"] == results["table1"]
    md = (tmp_path / "tables.md").read_text()
    assert "(m) ED+S + U-net+S+M (VUNet)" in md and "GONet-t on the actual frames" in md
