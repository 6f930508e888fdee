"""FloorNet: a small U-net that maps a front-lens frame to its drivable-floor probabilities.

(B, 3, S, S) in [-1, 1] -> (B, S, S) logits. Four stride-2 levels (``width`` x 1, 2, 4, 8
channels, 3x3 convolutions, BatchNorm, ReLU), a decoder with skip connections that stops at
half resolution, and a bilinear upsampling of the logits to S: the floor's edges need no finer
detail than the footprint masks resolve, and the last full-resolution layers are the costly
ones on a CPU.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _block(in_ch: int, out_ch: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False),
                         nn.BatchNorm2d(out_ch), nn.ReLU(inplace=True))


class FloorNetModel(nn.Module):
    """Drivable-floor logits of front-lens frames (module docstring).

    Args:
        width: channels of the first level.
        image_size: S, a multiple of 16.
    """

    def __init__(self, width: int = 16, image_size: int = 128) -> None:
        super().__init__()
        if image_size % 16:
            raise ValueError(f"image_size must be a multiple of 16, got {image_size}")
        self.config = {"width": width, "image_size": image_size}
        chs = [width, 2 * width, 4 * width, 8 * width]
        self.down = nn.ModuleList([_block(3, chs[0], 2)] + [
            nn.Sequential(_block(chs[i - 1], chs[i], 2), _block(chs[i], chs[i], 1))
            for i in range(1, 4)])
        self.up = nn.ModuleList(_block(chs[i + 1] + chs[i], chs[i], 1) for i in range(3))
        self.head = nn.Conv2d(chs[0], 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        h = x
        for layer in self.down:
            h = layer(h)
            skips.append(h)
        for i in (2, 1, 0):
            h = F.interpolate(h, size=skips[i].shape[-2:], mode="bilinear", align_corners=False)
            h = self.up[i](torch.cat((h, skips[i]), dim=1))
        logits = self.head(h)
        return F.interpolate(logits, size=x.shape[-2:], mode="bilinear",
                             align_corners=False)[:, 0].float()
