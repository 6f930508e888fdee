"""Models, sampling convention, rollout, baselines and the public VUNet/GONet API (tiny, seeded)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vunet_gym.models import (
    DNET_VARIANTS,
    SNET_VARIANTS,
    DepthThresholdClassifier,
    DNet,
    GONetModel,
    OpticalFlowExtrapolation,
    SNet,
    VUNetModel,
    build_dnet_variant,
)
from vunet_gym.models.images import to_model, to_uint8
from vunet_gym.models.inference import for_inference
from vunet_gym.models.pretrained import GONet, VUNet, decision_latency
from vunet_gym.models.warp import identity_grid, sample

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _images(n: int, size: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, size, size, generator=g) * 2 - 1


def _calibrated(module: torch.nn.Module, *inputs: torch.Tensor) -> torch.nn.Module:
    """Give BatchNorm realistic running statistics (a few train-mode passes), then eval."""
    module.train()
    with torch.no_grad():
        for _ in range(2):
            module(*inputs)
    return module.eval()


# --- sampling convention ------------------------------------------------------------------------


def _chainer_sample(x: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """NumPy port of Chainer's spatial_transformer_sampler forward (v4), the authors' sampler."""
    b, c, h, w = x.shape
    u = (grid[:, 0].reshape(b, -1) + 1) * (w - 1) / 2 + 1
    v = (grid[:, 1].reshape(b, -1) + 1) * (h - 1) / 2 + 1
    x_pad = np.pad(x, ((0, 0), (0, 0), (1, 1), (1, 1)))
    u, v = u.clip(0, w + 1), v.clip(0, h + 1)
    u0 = np.floor(u).astype(int).clip(0, w)
    v0 = np.floor(v).astype(int).clip(0, h)
    u1, v1 = u0 + 1, v0 + 1
    out = np.empty((b, c, u.shape[1]))
    for i in range(b):
        px = x_pad[i]
        out[i] = (px[:, v0[i], u0[i]] * (u1[i] - u[i]) * (v1[i] - v[i])
                  + px[:, v0[i], u1[i]] * (u[i] - u0[i]) * (v1[i] - v[i])
                  + px[:, v1[i], u0[i]] * (u1[i] - u[i]) * (v[i] - v0[i])
                  + px[:, v1[i], u1[i]] * (u[i] - u0[i]) * (v[i] - v0[i]))
    return out.reshape(b, c, *grid.shape[2:])


def test_sampling_convention_on_hand_made_grid():
    image = torch.arange(16.0).reshape(1, 1, 4, 4)  # value = 4 * row + col
    third = 2 / 3  # one pixel in normalised units at 4 px
    points = [  # (x, y) -> expected value
        ((-1, -1), 0.0),  # top-left pixel centre
        ((1, -1), 3.0),  # channel 0 is x (column): top-right, not bottom-left
        ((-1, 1), 12.0),
        ((1, 1), 15.0),
        ((-1 + third, -1), 1.0),  # pixel centres sit at -1 + 2k/(W-1): align_corners=True
        ((0, 0), 7.5),  # mean of the centre four
        ((1 + third / 2, -1), 1.5),  # half a pixel outside: halfway to the zero padding
        ((2, 0), 0.0),  # far outside reads zero
    ]
    grid = torch.tensor([p for p, _ in points], dtype=torch.float32).T.reshape(1, 2, 1, -1)
    got = sample(image, grid).flatten().tolist()
    assert got == pytest.approx([v for _, v in points], abs=1e-5)


def test_sampling_matches_chainer_on_random_grids():
    g = torch.Generator().manual_seed(0)
    image = torch.rand(2, 3, 5, 7, generator=g)
    grid = torch.rand(2, 2, 6, 4, generator=g) * 2.6 - 1.3  # inside and outside [-1, 1]
    expected = _chainer_sample(image.double().numpy(), grid.double().numpy())
    np.testing.assert_allclose(sample(image, grid).numpy(), expected, atol=1e-5)


def test_identity_grid_reproduces_the_input():
    u8 = np.random.default_rng(0).integers(0, 256, (2, 128, 128, 3), dtype=np.uint8)
    x = to_model(u8)
    grid = identity_grid(128, 128).expand(2, -1, -1, -1)
    assert grid[0, 0, 0].tolist()[:2] == [-1.0, pytest.approx(-1 + 2 / 127)]  # x along width
    assert grid[0, 1, :2, 0].tolist() == [-1.0, pytest.approx(-1 + 2 / 127)]  # y along height
    y = sample(x, grid)
    assert (y - x).abs().max() < 5e-5  # float32 arithmetic of the sampler only
    np.testing.assert_array_equal(to_uint8(y), u8)  # exact at the uint8 edge


def test_dnet_with_zero_flow_and_equal_inputs_reproduces_the_input():
    dnet = DNet(4, 32).eval()
    torch.nn.init.zeros_(dnet.decoder.head.weight)
    torch.nn.init.zeros_(dnet.decoder.head.bias)
    u8 = np.random.default_rng(1).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    x = to_model(u8)
    with torch.no_grad():
        parts = dnet.parts(x, x)
    assert torch.allclose(parts.weight_prev, torch.full_like(parts.weight_prev, 0.5))
    np.testing.assert_array_equal(to_uint8(parts.image), u8)


# --- shapes -------------------------------------------------------------------------------------


@pytest.mark.parametrize("width,size", [(4, 32), (8, 64), (4, 128)])
@torch.no_grad()
def test_snet_and_dnet_shapes(width, size):
    x = _images(3, size)
    for skips in (False, True):
        for sampling in (False, True):
            out = SNet(width, size, skips=skips, sampling=sampling)(x, torch.zeros(3, 2))
            assert out.shape == (3, 3, size, size) and out.dtype == torch.float32
    dnet = DNet(width, size)
    parts = dnet.parts(x, x.flip(-1))
    assert parts.image.shape == (3, 3, size, size)
    assert torch.allclose(parts.weight_prev + parts.weight_cur, torch.ones(3, 1, size, size))
    assert 0.11 < float(parts.weight_cur.min()) and float(parts.weight_cur.max()) < 0.89


def test_encoder_reaches_a_one_by_one_code():
    for size, depth in ((32, 5), (128, 7)):
        hs = SNet(4, size).encode(_images(2, size))
        assert len(hs) == depth + 1 and hs[-1].shape == (2, 32, 1, 1)
    with pytest.raises(ValueError, match="power of two"):
        SNet(4, 48)


@pytest.mark.parametrize("scenes,paths,steps", [(1, 5, 4), (2, 1, 1), (2, 3, 2)])
def test_rollout_shapes_with_and_without_dnet(scenes, paths, steps):
    size = 32
    snet = SNet(4, size).eval()
    prev, cur = _images(scenes, size, 1), _images(scenes, size, 2)
    twists = torch.rand(scenes, paths, steps, 2)
    for dnet in (DNet(4, size).eval(), None, OpticalFlowExtrapolation()):
        with torch.no_grad():
            out = VUNetModel(snet, dnet).rollout(prev, cur, torch.zeros(scenes, 2), twists)
        assert out.shape == (scenes, paths, steps, 3, size, size)
        assert torch.isfinite(out).all()


def _authors_rollout(snet, dnet, prev, cur, prev_twist, twists):
    """Literal transcription of the authors' loop (original-code.md 3.2-3.3), one path."""
    xkg, xcg, preds = prev, cur, []
    for k in range(twists.shape[0]):
        if k > 0:
            xkg, xcg = xcg, preds[-1]
        measured = prev_twist if k == 0 else twists[k - 1]
        xkp = snet(xkg, measured[None])
        gencf = snet(xcg, twists[k][None])
        genkf = snet(xkp, twists[k][None])
        preds.append(dnet(genkf, gencf))
    return torch.cat(preds)


def test_rollout_equals_the_authors_loop():
    size = 32
    x = _images(8, size, 3)
    snet = _calibrated(SNet(4, size), x, torch.rand(8, 2))
    dnet = _calibrated(DNet(4, size), x, x.roll(1, 0))
    prev, cur = _images(2, size, 4), _images(2, size, 5)
    prev_twist = torch.tensor([[0.2, 0.1], [0.0, -0.3]])
    twists = torch.rand(2, 3, 4, 2) - 0.5
    with torch.no_grad():
        out = VUNetModel(snet, dnet).rollout(prev, cur, prev_twist, twists)
        for b in range(2):
            for p in range(3):
                ref = _authors_rollout(snet, dnet, prev[b:b + 1], cur[b:b + 1], prev_twist[b],
                                       twists[b, p])
                torch.testing.assert_close(out[b, p], ref, atol=1e-5, rtol=0)


def test_gonet_shapes_and_lstm_state():
    x = _images(3, 32)
    p, state = GONetModel(4, 32).eval()(x)
    assert p.shape == (3,) and state is None and ((p > 0) & (p < 1)).all()
    f = GONetModel(4, 32).features(x)
    assert f.residual.shape == (3, 3, 32, 32) and f.dis_diff.shape == (3, 32, 2, 2)
    temporal = GONetModel(4, 32, temporal=True).eval()
    p, state = temporal(x)
    p2, state2 = temporal(x, state)
    assert p.shape == (3,) and state[0].shape == (3, 30) and not torch.equal(p, p2)


def test_baseline_variants_build_and_run():
    x = _images(2, 32)
    for name, variant in SNET_VARIANTS.items():
        out = variant.build(4, 32)(x, torch.zeros(2, 2))
        assert out.shape == x.shape, name
    for name in DNET_VARIANTS:
        assert build_dnet_variant(name, 4, 32)(x, x).shape == x.shape, name
    with pytest.raises(ValueError, match="unknown DNet variant"):
        build_dnet_variant("flownet")


def _moving_square(step: int, size: int = 64) -> np.ndarray:
    """A textured square moving 2 px right per frame on a textured background."""
    rng = np.random.default_rng(7)
    ys, xs = np.mgrid[:size, :size]
    background = (128 + 60 * np.sin(xs / 3.0) * np.cos(ys / 4.0)).astype(np.uint8)
    image = np.repeat(background[..., None], 3, axis=2)
    patch = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    x0 = 16 + 2 * step
    image[24:40, x0:x0 + 16] = patch
    return image


@pytest.mark.parametrize("method", ["dis", "farneback"])
def test_optical_flow_extrapolation_moves_objects_on(method):
    prev, cur, nxt = (_moving_square(i) for i in range(3))
    pred = OpticalFlowExtrapolation(method).extrapolate(prev, cur)
    err = np.abs(pred.astype(int) - nxt).mean()
    assert pred.shape == cur.shape and pred.dtype == np.uint8
    assert err < 0.7 * np.abs(cur.astype(int) - nxt).mean()  # better than copying the frame


def test_depth_threshold_fits_the_best_threshold():
    rng = np.random.default_rng(0)
    near = rng.uniform(0.6, 0.9, (20, 8, 8))  # obstacle within 0.9 m: untraversable
    far = rng.uniform(1.5, 4.0, (20, 8, 8))
    depths = np.concatenate((near, far))
    depths[0, :4] = np.nan  # dropouts are ignored
    labels = np.r_[np.zeros(20, bool), np.ones(20, bool)]
    clf = DepthThresholdClassifier()
    with pytest.raises(ValueError, match="threshold is not set"):
        clf.predict(depths)
    threshold = clf.fit(depths, labels)
    assert 0.6 < threshold < 1.6
    np.testing.assert_array_equal(clf.predict(depths), labels)
    assert DepthThresholdClassifier(1.0).predict(np.full((4, 4), np.nan)).tolist() == [True]


# --- fast inference -----------------------------------------------------------------------------


def test_folded_batchnorm_matches_and_bf16_runs():
    # bf16 numerics: the shipped nets on rendered frames, tests/test_shipped_weights.py
    size = 32
    x = _images(4, size, 8)
    tw = torch.rand(4, 2)
    snet = _calibrated(SNet(8, size), x, tw)
    dnet = _calibrated(DNet(8, size), x, x.roll(1, 0))
    gonet = _calibrated(GONetModel(8, size), x)
    with torch.no_grad():
        for net, args in ((snet, (x, tw)), (dnet, (x, x.roll(1, 0))), (gonet, (x,))):
            ref = net(*args)
            ref = ref[0] if isinstance(ref, tuple) else ref
            fast = for_inference(net, "cpu", bf16=False)(*args)
            fast = fast[0] if isinstance(fast, tuple) else fast
            torch.testing.assert_close(fast, ref, atol=1e-4, rtol=0)
            with torch.autocast("cpu", torch.bfloat16):
                low = for_inference(net, "cpu", bf16=True)(*args)
            low = low[0] if isinstance(low, tuple) else low
            assert low.dtype == torch.float32 and bool(torch.isfinite(low).all())


def test_bf16_copy_casts_linears_once_and_keeps_the_classifier_float32():
    size = 32
    x = _images(4, size, 10)
    gonet = _calibrated(GONetModel(8, size), x)
    fast = for_inference(gonet, "cpu", bf16=True)
    assert fast.gen.l0.weight.dtype == fast.invg.l4.weight.dtype == torch.bfloat16
    assert fast.classifier.l_img.weight.dtype == torch.float32
    autocast_cast = for_inference(gonet, "cpu", bf16=True)  # linears cast by autocast per call
    autocast_cast.gen.l0.float()
    autocast_cast.invg.l4.float()
    with torch.no_grad(), torch.autocast("cpu", torch.bfloat16):
        torch.testing.assert_close(fast(x)[0], autocast_cast(x)[0], atol=0, rtol=0)


# --- public API ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def vunet() -> VUNet:
    torch.manual_seed(0)
    x = _images(4, 32, 9)
    model = VUNetModel(_calibrated(SNet(4, 32), x, torch.rand(4, 2)),
                       _calibrated(DNet(4, 32), x, x.roll(1, 0)))
    return VUNet(model, precision="fp32")


def test_vunet_predict_formats(vunet):
    rng = np.random.default_rng(0)
    prev, cur = (rng.integers(0, 256, (32, 32, 3), dtype=np.uint8) for _ in range(2))
    twists = np.zeros((5, 4, 2), np.float32)
    out = vunet.predict(prev, cur, [0.2, 0.0], twists)
    assert out.shape == (5, 4, 32, 32, 3) and out.dtype == np.uint8
    as_float = vunet.predict(to_model(prev)[0], to_model(cur), torch.zeros(2), twists)
    assert isinstance(as_float, torch.Tensor) and as_float.shape == (5, 4, 3, 32, 32)
    np.testing.assert_array_equal(to_uint8(as_float), out)
    numpy_float = vunet.predict(to_model(prev).numpy(), to_model(cur).numpy(), [0, 0], twists)
    assert isinstance(numpy_float, np.ndarray) and numpy_float.dtype == np.float32


def test_maps_move_as_the_frames_move(vunet):
    """A map that equals a frame's red channel comes out as the red channel of the frames
    VUNet predicts, on every path and step: the maps follow the same grids and masks; the
    frames beside them are the plain rollout's."""
    torch.manual_seed(1)
    prev, cur = _images(2, 32, 3), _images(2, 32, 4)
    prev_twist, twists = torch.rand(2, 2) - 0.5, torch.rand(2, 3, 4, 2) - 0.5
    frames = vunet.rollout(prev, cur, prev_twist, twists)
    with_maps, maps = vunet.rollout_with_maps(prev, cur, prev_twist, twists, prev[:, :1],
                                              cur[:, :1])
    assert maps.shape == (2, 3, 4, 1, 32, 32)
    torch.testing.assert_close(maps, frames[:, :, :, :1], atol=1e-5, rtol=0)
    torch.testing.assert_close(with_maps, frames, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="maps must be"):
        vunet.rollout_with_maps(prev, cur, prev_twist, twists, prev[:, :1], cur[:1, :1])


def test_move_maps_is_the_rollouts_maps_for_one_frame_pair(vunet):
    """The numpy interface the shield calls: uint8 frames and (S, S) maps in, the maps of
    ``rollout_with_maps`` out as (paths, steps, S, S); bad maps and float frames are refused."""
    rng = np.random.default_rng(2)
    prev, cur = (rng.integers(0, 256, (32, 32, 3), dtype=np.uint8) for _ in range(2))
    maps = rng.random((2, 32, 32)).astype(np.float32)
    twists = (rng.random((3, 4, 2)) - 0.5).astype(np.float32)
    moved = vunet.move_maps(prev, cur, np.array([0.2, 0.1]), twists, maps[0], maps[1])
    assert moved.shape == (3, 4, 32, 32) and moved.dtype == np.float32
    _, reference = vunet.rollout_with_maps(
        to_model(prev), to_model(cur), torch.tensor([[0.2, 0.1]]), torch.from_numpy(twists)[None],
        torch.from_numpy(maps[:1])[None], torch.from_numpy(maps[1:])[None])
    np.testing.assert_allclose(moved, reference[0, :, :, 0].numpy(), atol=1e-6)
    for bad, match in (((maps[0, :16], maps[1]), "prev_map must be"),
                       ((maps[0], np.full((32, 32), np.nan, np.float32)), "cur_map must be"),
                       ((maps[0], maps[1] > 0.5), "cur_map must be")):
        with pytest.raises(ValueError, match=match):
            vunet.move_maps(prev, cur, np.zeros(2), twists, *bad)
    with pytest.raises(ValueError, match="uint8 numpy"):
        vunet.move_maps(to_model(prev)[0].numpy(), cur, np.zeros(2), twists, *maps)


FLOAT_FRAME = np.zeros((3, 32, 32), np.float32)


@pytest.mark.parametrize("bad,match", [
    ({"prev": np.zeros((16, 16, 3), np.uint8)}, "prev has shape"),
    ({"cur": np.zeros((32, 32, 3), np.float32)}, "cur has shape"),
    ({"prev": FLOAT_FRAME, "cur": np.full((3, 32, 32), 2.0, np.float32)}, "cur has values"),
    ({"prev": FLOAT_FRAME, "cur": FLOAT_FRAME.astype(np.int64)}, "cur has dtype"),
    ({"cur": [[0]]}, "cur must be"),
    ({"cur": FLOAT_FRAME}, "same kind"),
    ({"prev_twist": [0.0, 0.0, 0.0]}, "prev_twist must be"),
    ({"twists": np.zeros((5, 2))}, "twists must be"),
    ({"twists": np.full((1, 1, 2), np.nan)}, "twists must be"),
])
def test_vunet_predict_rejects_bad_input(vunet, bad, match):
    args = {"prev": np.zeros((32, 32, 3), np.uint8), "cur": np.zeros((32, 32, 3), np.uint8),
            "prev_twist": [0.0, 0.0], "twists": np.zeros((2, 3, 2))}
    with pytest.raises(ValueError, match=match):
        vunet.predict(**{**args, **bad})


def test_gonet_traversability_formats_and_errors():
    gonet = GONet(width=4, image_size=32, precision="fp32")
    u8 = np.random.default_rng(0).integers(0, 256, (6, 32, 32, 3), dtype=np.uint8)
    p = gonet.traversability(u8)
    assert p.shape == (6,) and p.dtype == np.float32 and ((p >= 0) & (p <= 1)).all()
    np.testing.assert_allclose(gonet.traversability(u8[0]), p[:1], atol=1e-6)
    np.testing.assert_allclose(gonet.traversability(to_model(u8)), p, atol=1e-6)
    with pytest.raises(ValueError, match="images has shape"):
        gonet.traversability(np.zeros((3, 32, 32), np.float32))
    with pytest.raises(ValueError, match="only used by GONet-t"):
        gonet.traversability(u8, state=(torch.zeros(6, 30), torch.zeros(6, 30)))
    temporal = GONet(width=4, image_size=32, temporal=True, precision="fp32")
    probs, state = temporal.traversability(u8, return_state=True)
    assert probs.shape == (6,) and state[0].shape == (1, 30)


def test_gonet_sequences_run_independent_lstms_from_a_shared_state():
    temporal = GONet(width=4, image_size=32, temporal=True, precision="fp32")
    u8 = np.random.default_rng(1).integers(0, 256, (3, 4, 32, 32, 3), dtype=np.uint8)
    _, start = temporal.traversability(u8[0, :2], return_state=True)
    p, state = temporal.sequences(u8, start)
    assert p.shape == (3, 4) and state[0].shape == (3, 30)
    for b in range(3):  # each row equals its own sequence run alone from the same state
        alone, last = temporal.traversability(u8[b], start, return_state=True)
        np.testing.assert_allclose(p[b], alone, atol=1e-5)
        torch.testing.assert_close(state[1][b], last[1][0], atol=1e-5, rtol=0)
    fresh, _ = temporal.sequences(u8)
    assert not np.allclose(fresh, p, atol=1e-4)  # the state matters
    core = GONet(width=4, image_size=32, precision="fp32")
    p_core, none = core.sequences(to_model(u8.reshape(12, 32, 32, 3)).reshape(3, 4, 3, 32, 32))
    assert none is None
    np.testing.assert_allclose(p_core.ravel(), core.traversability(u8.reshape(12, 32, 32, 3)),
                               atol=1e-6)
    with pytest.raises(ValueError, match=r"\(B, T, H, W, 3\)"):
        core.sequences(u8[0])
    with pytest.raises(ValueError, match="only used by GONet-t"):
        core.sequences(u8, start)


def test_save_and_load_round_trip_is_bit_identical(tmp_path, vunet):
    path = tmp_path / "weights" / "vunet.safetensors"
    vunet.save_pretrained(path, {"data": "test", "steps": 0})
    card = json.loads(path.with_suffix(".json").read_text())
    assert card["data"] == "test" and card["config"]["snet"]["width"] == 4
    assert not list(path.parent.glob("*.tmp"))
    loaded = VUNet.from_pretrained(path, precision="fp32")
    prev, cur = _images(1, 32, 10), _images(1, 32, 11)
    twists = torch.rand(3, 2, 2)
    torch.testing.assert_close(loaded.predict(prev, cur, [0.1, 0.0], twists),
                               vunet.predict(prev, cur, [0.1, 0.0], twists), atol=0, rtol=0)

    gonet = GONet(width=4, image_size=32, precision="fp32")
    gpath = tmp_path / "gonet.safetensors"
    gonet.save_pretrained(gpath, {"data": "test"})
    images = _images(4, 32, 12)
    np.testing.assert_array_equal(GONet.from_pretrained(gpath, precision="fp32")
                                  .traversability(images), gonet.traversability(images))


def test_missing_weights_name_the_file_and_the_command(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"vunet\.safetensors.*vunet-gym train"):
        VUNet.from_pretrained(tmp_path / "vunet.safetensors")
    with pytest.raises(FileNotFoundError, match=r"gonet\.safetensors.*vunet-gym train gonet"):
        GONet.from_pretrained(tmp_path / "gonet.safetensors")
    with pytest.raises(FileNotFoundError, match=r"gonet-t\.safetensors.*train gonet-t`"):
        GONet.from_pretrained(tmp_path / "gonet-t.safetensors")


def test_decision_latency_reports_milliseconds(vunet):
    timing = decision_latency(vunet, GONet(width=4, image_size=32, precision="fp32"), paths=2,
                              steps=2, repeats=2)
    assert 0 < timing["min_ms"] <= timing["median_ms"]
