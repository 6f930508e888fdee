"""L1 and SSIM as DESIGN.md defines them, SSIM checked against scikit-image."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.metrics import structural_similarity

from vunet_gym.evaluation.metrics import l1, ssim


def _pair(seed: int, shape=(3, 64, 48, 3)) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[: shape[1], : shape[2]]
    smooth = 128 + 80 * np.sin(xs / 5.0 + seed)[..., None] * np.cos(ys / 7.0)[..., None]
    a = np.clip(smooth + rng.normal(0, 20, shape), 0, 255).astype(np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-50, 50, shape), 0, 255).astype(np.uint8)
    return a, b


def _skimage(a: np.ndarray, b: np.ndarray) -> float:
    return structural_similarity(a / 255.0, b / 255.0, gaussian_weights=True, sigma=1.5,
                                 use_sample_covariance=False, data_range=1, channel_axis=-1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ssim_matches_skimage_valid_windows(seed):
    a, b = _pair(seed)
    expected = np.array([_skimage(x, y) for x, y in zip(a, b, strict=True)])
    np.testing.assert_allclose(ssim(a, b), expected, rtol=0, atol=1e-12)
    assert ssim(a[0], b[0]) == pytest.approx(expected[0], abs=1e-12)


def test_ssim_properties():
    a, b = _pair(3)
    assert ssim(a[0], a[0]) == pytest.approx(1.0, abs=1e-12)
    assert ssim(a[0], b[0]) == pytest.approx(ssim(b[0], a[0]), abs=1e-12)
    assert ssim(a[0], b[0]) < 1
    result = ssim(a, b)
    assert isinstance(result, np.ndarray) and result.shape == (3,)
    assert isinstance(ssim(a[0], b[0]), float)
    flat = np.zeros((11, 11, 3), np.uint8)
    assert ssim(flat, flat) == pytest.approx(1.0)  # one valid window


def test_l1_on_unit_range():
    black, white = np.zeros((8, 8, 3), np.uint8), np.full((8, 8, 3), 255, np.uint8)
    assert l1(black, white) == 1.0 and l1(white, white) == 0.0
    grey = np.full((2, 8, 8, 3), 51, np.uint8)
    np.testing.assert_allclose(l1(grey, np.zeros_like(grey)), [0.2, 0.2])


@pytest.mark.parametrize("fn", [l1, ssim])
def test_metrics_reject_bad_input(fn):
    good = np.zeros((16, 16, 3), np.uint8)
    with pytest.raises(ValueError, match="pred must be a uint8"):
        fn(good.astype(np.float32), good)
    with pytest.raises(ValueError, match="target must be"):
        fn(good, good[..., :2])
    with pytest.raises(ValueError, match="same shape"):
        fn(good, np.zeros((16, 15, 3), np.uint8))
    with pytest.raises(ValueError, match="target must be a uint8"):
        fn(good, [[0]])


def test_ssim_needs_a_full_window():
    small = np.zeros((10, 32, 3), np.uint8)
    with pytest.raises(ValueError, match="at least 11x11"):
        ssim(small, small)
