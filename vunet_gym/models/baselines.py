"""The baselines of the paper's Tables I and II.

- SNet variants (Table II rows b-g): ED, ED+GAN, U-net, U-net+GAN, U-net+S and ED+S (= SNet), all
  the ``SNet`` class; the "+GAN" rows differ only in training (an adversarial term).
- DNet variants (Table I, Table II rows h-m): U-net+S+M (= DNet), ED+S+M, the single-image
  ED+S / U-net+S, all the ``DNet`` class, and OF, optical-flow extrapolation with OpenCV.
- Kinect row (a): a depth threshold classifier, its threshold fit on validation data.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import torch

from vunet_gym.models.dnet import DNet
from vunet_gym.models.images import to_model, to_uint8
from vunet_gym.models.snet import SNet


@dataclass(frozen=True)
class SNetVariant:
    """An SNet-variant row: architecture flags and whether training adds a GAN term."""

    skips: bool
    sampling: bool
    gan: bool = False

    def build(self, width: int = 16, image_size: int = 128) -> SNet:
        return SNet(width, image_size, skips=self.skips, sampling=self.sampling)


SNET_VARIANTS: dict[str, SNetVariant] = {
    "ed": SNetVariant(skips=False, sampling=False),
    "ed+gan": SNetVariant(skips=False, sampling=False, gan=True),
    "unet": SNetVariant(skips=True, sampling=False),
    "unet+gan": SNetVariant(skips=True, sampling=False, gan=True),
    "ed+s": SNetVariant(skips=False, sampling=True),  # SNet
    "unet+s": SNetVariant(skips=True, sampling=True),
}

DNET_VARIANTS: dict[str, dict[str, bool]] = {
    "unet+s+m": {"skips": True, "merge": True},  # DNet
    "ed+s+m": {"skips": False, "merge": True},
    "unet+s": {"skips": True, "merge": False},
    "ed+s": {"skips": False, "merge": False},
}


def build_dnet_variant(name: str, width: int = 16, image_size: int = 128) -> DNet:
    """A learned DNet variant by its Table I name (``DNET_VARIANTS``); OF is not learned."""
    if name not in DNET_VARIANTS:
        raise ValueError(f"unknown DNet variant {name!r}; expected one of {sorted(DNET_VARIANTS)}")
    return DNet(width, image_size, **DNET_VARIANTS[name])


class OpticalFlowExtrapolation:
    """OF baseline: next = current warped by the current->previous flow (constant velocity).

    If a pixel moved by d from previous to current, the flow from current to previous is -d at
    its current position, and with constant velocity ``next(p) ~= cur(p + flow(p))``. The paper
    used FlowNet; this uses OpenCV (DIS, preset medium, or Farneback), no learned weights.
    Deterministic, runs on the CPU in NumPy/OpenCV.
    """

    def __init__(self, method: Literal["dis", "farneback"] = "dis") -> None:
        if method not in ("dis", "farneback"):
            raise ValueError(f"method must be 'dis' or 'farneback', got {method!r}")
        self.method = method

    def flow(self, prev_gray: np.ndarray, cur_gray: np.ndarray) -> np.ndarray:
        """Flow (H, W, 2) float32 in pixels from current to previous, uint8 (H, W) inputs."""
        if self.method == "dis":
            dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
            return dis.calc(cur_gray, prev_gray, None)
        return cv2.calcOpticalFlowFarneback(cur_gray, prev_gray, None, 0.5, 3, 15, 3, 5, 1.2, 0)

    def extrapolate(self, prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
        """uint8 (H, W, 3) previous and current frames -> uint8 (H, W, 3) predicted next."""
        gray = [cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in (prev, cur)]
        flow = self.flow(*gray)
        h, w = flow.shape[:2]
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        return cv2.remap(cur, xs + flow[..., 0], ys + flow[..., 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def __call__(self, prev: torch.Tensor, cur: torch.Tensor) -> torch.Tensor:
        """DNet interface: (B, 3, S, S) float in [-1, 1] each -> (B, 3, S, S) float32."""
        pairs = zip(to_uint8(prev), to_uint8(cur), strict=True)
        out = to_model(np.stack([self.extrapolate(p, c) for p, c in pairs]))
        return out.to(cur.device)


class DepthThresholdClassifier:
    """Kinect baseline: untraversable if obstacles are closer than a threshold.

    The statistic is the ``quantile`` of the valid depths of an image (finite and > 0; a low
    quantile rather than the minimum, so single noisy pixels do not decide). An image without a
    valid pixel counts as free, like a sensor that reads nothing. ``fit`` picks the threshold
    with the highest accuracy on (validation) data, as the paper does.
    """

    def __init__(self, threshold: float | None = None, quantile: float = 0.01) -> None:
        self.threshold = threshold
        self.quantile = quantile

    def closest(self, depths: np.ndarray) -> np.ndarray:
        """(N, H, W) or (H, W) depth in metres -> (N,) low-quantile distance in metres."""
        depths = np.asarray(depths, dtype=np.float64)
        if depths.ndim == 2:
            depths = depths[None]
        if depths.ndim != 3:
            raise ValueError(f"depths must be (H, W) or (N, H, W) metres, got {depths.shape}")
        out = np.full(len(depths), np.inf)
        for i, d in enumerate(depths):
            valid = d[np.isfinite(d) & (d > 0)]
            if valid.size:
                out[i] = np.quantile(valid, self.quantile)
        return out

    def fit(self, depths: np.ndarray, traversable: np.ndarray) -> float:
        """Choose and store the threshold (metres) that maximises accuracy; returns it."""
        stat = self.closest(depths)
        labels = np.asarray(traversable, dtype=bool)
        if labels.shape != stat.shape:
            raise ValueError(f"traversable must be ({len(stat)},) bool, got {labels.shape}")
        finite = np.unique(stat[np.isfinite(stat)])
        candidates = np.concatenate(([0.0], (finite[:-1] + finite[1:]) / 2, finite + 1e-6))
        accuracy = [np.mean((stat >= t) == labels) for t in candidates]
        self.threshold = float(candidates[int(np.argmax(accuracy))])
        return self.threshold

    def predict(self, depths: np.ndarray) -> np.ndarray:
        """(N,) bool, True = traversable (nothing closer than the threshold)."""
        if self.threshold is None:
            raise ValueError("threshold is not set: pass it or call fit() on validation data")
        return self.closest(depths) >= self.threshold
