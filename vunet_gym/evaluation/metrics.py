"""Image metrics of the paper's tables, on uint8 RGB images, exactly as DESIGN.md defines them.

- ``l1``: mean absolute difference of the images scaled to [0, 1].
- ``ssim``: Wang et al. 2004 with an 11x11 Gaussian window (sigma 1.5, normalised), K1 = 0.01,
  K2 = 0.03, data range 1, population (biased) covariance, averaged over the *valid* windows only
  (no padding: an H x W image has (H-10) x (W-10) windows) and then over the three channels.

Both take one image (H, W, 3) and return a float, or a batch (N, H, W, 3) and return (N,)
float64, one value per image (average it yourself for a table). ``ssim`` equals
``skimage.metrics.structural_similarity(a, b, gaussian_weights=True, sigma=1.5,
use_sample_covariance=False, data_range=1, channel_axis=-1)`` on the images scaled to [0, 1]:
skimage filters with a reflected border and then crops (win - 1) // 2 = 5 pixels, which leaves
exactly the valid windows (tests/test_metrics.py checks it).
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

WINDOW = 11
SIGMA = 1.5
K1, K2 = 0.01, 0.03


def _gaussian_window() -> np.ndarray:
    x = np.arange(WINDOW, dtype=np.float64) - (WINDOW - 1) / 2
    g = np.exp(-(x**2) / (2 * SIGMA**2))
    return g / g.sum()


_GAUSS = _gaussian_window()


def _as_unit(images: np.ndarray, name: str) -> np.ndarray:
    """uint8 (H, W, 3) or (N, H, W, 3) -> float64 (N, H, W, 3) in [0, 1]."""
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8:
        kind = images.dtype if isinstance(images, np.ndarray) else type(images).__name__
        raise ValueError(
            f"{name} must be a uint8 numpy array (H, W, 3) or (N, H, W, 3), got {kind}"
        )
    if images.ndim not in (3, 4) or images.shape[-1] != 3:
        raise ValueError(f"{name} must be (H, W, 3) or (N, H, W, 3) uint8, got {images.shape}")
    x = images.astype(np.float64) / 255.0
    return x[None] if x.ndim == 3 else x


def _pair(pred: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p, t = _as_unit(pred, "pred"), _as_unit(target, "target")
    if p.shape != t.shape:
        raise ValueError(f"pred and target must have the same shape, got {pred.shape} and "
                         f"{target.shape}")
    return p, t


def _result(values: np.ndarray, batched: bool) -> float | np.ndarray:
    return values if batched else float(values[0])


def l1(pred: np.ndarray, target: np.ndarray) -> float | np.ndarray:
    """Mean |pred - target| on [0, 1]; float for (H, W, 3), (N,) float64 for (N, H, W, 3)."""
    p, t = _pair(pred, target)
    return _result(np.abs(p - t).mean(axis=(1, 2, 3)), pred.ndim == 4)


def _filter_valid(x: np.ndarray) -> np.ndarray:
    """Separable Gaussian filter over axes 1, 2 of (N, H, W, C), valid windows only."""
    x = sliding_window_view(x, WINDOW, axis=1) @ _GAUSS  # (N, H-10, W, C)
    return sliding_window_view(x, WINDOW, axis=2) @ _GAUSS  # (N, H-10, W-10, C)


def ssim(pred: np.ndarray, target: np.ndarray) -> float | np.ndarray:
    """Mean SSIM (see module docstring); float for (H, W, 3), (N,) float64 for (N, H, W, 3).

    Images must be at least 11x11.
    """
    p, t = _pair(pred, target)
    if min(p.shape[1:3]) < WINDOW:
        raise ValueError(f"ssim needs images of at least {WINDOW}x{WINDOW}, got {pred.shape}")
    c1, c2 = K1**2, K2**2
    mu_p, mu_t = _filter_valid(p), _filter_valid(t)
    var_p = _filter_valid(p * p) - mu_p**2
    var_t = _filter_valid(t * t) - mu_t**2
    cov = _filter_valid(p * t) - mu_p * mu_t
    num = (2 * mu_p * mu_t + c1) * (2 * cov + c2)
    s = num / ((mu_p**2 + mu_t**2 + c1) * (var_p + var_t + c2))
    return _result(s.mean(axis=(1, 2, 3)), pred.ndim == 4)
