"""Conversions between uint8 RGB images (the edges of the system) and the nets' float range.

As in the authors' code (original-code.md 1.7): ``x = (u - 128) / 128`` in [-1, 0.992] and back
``u = clip(round(x * 128 + 128), 0, 255)``, which round-trips every uint8 value exactly.
"""

from __future__ import annotations

import numpy as np
import torch


def to_float(images: np.ndarray) -> torch.Tensor:
    """uint8 (..., H, W, 3) -> float32 (..., 3, H, W) in [-1, 1), any leading dimensions."""
    x = torch.from_numpy(np.ascontiguousarray(images)).float().sub_(128.0).div_(128.0)
    return x.movedim(-1, -3)


def to_model(images: np.ndarray) -> torch.Tensor:
    """uint8 (H, W, 3) or (N, H, W, 3) -> float32 (N, 3, H, W) in [-1, 1)."""
    x = to_float(images)
    return x[None] if x.ndim == 3 else x


def to_uint8(images: torch.Tensor) -> np.ndarray:
    """float (..., 3, H, W) in [-1, 1] -> uint8 (..., H, W, 3) (clipped, rounded)."""
    u = (images.detach().float() * 128.0 + 128.0).round().clamp(0, 255).to(torch.uint8)
    return u.movedim(-3, -1).cpu().numpy()
