"""pix2pix building blocks shared by SNet, DNet and their baselines (original-code.md 1.1-1.3, 2.1).

Widths follow pix2pix scaled by ``width`` (64 = the paper): encoder level ``i`` has
``width * min(2**i, 8)`` channels, so at 128 px the levels are 64, 128, 256, 512, 512, 512, 512,
512. The encoder halves the image ``log2(image_size)`` times, down to a 1x1 code (7 times at
128 px, 5 at 32 px).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

BN_EPS = 2e-5  # Chainer BatchNormalization defaults: eps 2e-5, decay 0.9 (= torch momentum 0.1)
LEAKY_SLOPE = 0.2  # Chainer F.leaky_relu default


def encoder_channels(width: int, depth: int) -> list[int]:
    """Channels of encoder levels 0..depth: ``width * min(2**i, 8)``."""
    return [width * min(2**i, 8) for i in range(depth + 1)]


def depth_for(image_size: int) -> int:
    """Number of stride-2 levels from ``image_size`` px down to 1x1 (7 at 128 px)."""
    depth = int(round(math.log2(image_size))) if image_size > 0 else 0
    if image_size < 16 or 2**depth != image_size:
        raise ValueError(f"image_size must be a power of two >= 16, got {image_size}")
    return depth


class CBR(nn.Module):
    """Conv(k4 s2 p1) or Deconv(k4 s2 p1) -> BatchNorm -> optional Dropout(0.5) -> activation."""

    def __init__(
        self, in_ch: int, out_ch: int, *, down: bool, leaky: bool, dropout: bool = False
    ) -> None:
        super().__init__()
        conv = nn.Conv2d if down else nn.ConvTranspose2d
        self.conv = conv(in_ch, out_ch, 4, 2, 1)
        self.bn = nn.BatchNorm2d(out_ch, eps=BN_EPS)
        self.dropout = nn.Dropout(0.5) if dropout else nn.Identity()
        self.leaky = leaky

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.dropout(self.bn(self.conv(x)))
        return F.leaky_relu(h, LEAKY_SLOPE) if self.leaky else F.relu(h)


class Encoder(nn.Module):
    """pix2pix encoder: (B, in_ch, S, S) -> list of depth+1 maps, the last (B, 8*width, 1, 1)."""

    def __init__(self, in_ch: int, width: int, image_size: int) -> None:
        super().__init__()
        depth = depth_for(image_size)
        self.channels = encoder_channels(width, depth)
        self.c0 = nn.Conv2d(in_ch, self.channels[0], 3, 1, 1)
        self.down = nn.ModuleList(
            CBR(self.channels[i - 1], self.channels[i], down=True, leaky=True)
            for i in range(1, depth + 1)
        )

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        hs = [F.leaky_relu(self.c0(x), LEAKY_SLOPE)]
        for layer in self.down:
            hs.append(layer(hs[-1]))
        return hs


class Decoder(nn.Module):
    """pix2pix decoder from the 1x1 code (plus ``extra_ch`` channels, e.g. the twist) to
    (B, out_ch, S, S) in (-1, 1) (tanh).

    ``skips``: concatenate encoder level maps as in the U-net; else an encoder-decoder (ED).
    ``dropout_layers``: how many of the first up-layers use Dropout(0.5) (pix2pix U-net: 3).
    The tanh runs in float32 even under autocast: a bfloat16 tanh output near 1 has a
    resolution of about half a pixel at 128 px, while rounding the pre-activation to bfloat16
    moves a sampling point by at most about 0.1 px.
    """

    def __init__(
        self,
        channels: list[int],
        out_ch: int,
        *,
        skips: bool,
        extra_ch: int = 0,
        dropout_layers: int = 0,
    ) -> None:
        super().__init__()
        depth = len(channels) - 1
        grow = 2 if skips else 1
        in_chs = [channels[depth] + extra_ch]
        in_chs += [channels[depth - i] * grow for i in range(1, depth)]
        self.up = nn.ModuleList(
            CBR(in_chs[i], channels[depth - 1 - i], down=False, leaky=False,
                dropout=i < dropout_layers)
            for i in range(depth)
        )
        self.head = nn.Conv2d(channels[0] * grow, out_ch, 3, 1, 1)
        self.skips = skips

    def forward(self, hs: list[torch.Tensor], extra: torch.Tensor | None = None) -> torch.Tensor:
        """``hs``: encoder maps (batch B); ``extra``: (B, extra_ch, 1, 1) or None."""
        h = hs[-1] if extra is None else torch.cat((hs[-1], extra.to(hs[-1].dtype)), dim=1)
        for i, layer in enumerate(self.up):
            if i > 0 and self.skips:
                h = torch.cat((h, hs[-i - 1]), dim=1)
            h = layer(h)
        if self.skips:
            h = torch.cat((h, hs[0]), dim=1)
        return torch.tanh(self.head(h).float())


def init_normal(module: nn.Module, std: float = 0.02) -> None:
    """Chainer-style init: conv/deconv/linear weights ~ N(0, std), biases 0; BN gamma 1, beta 0."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d | nn.ConvTranspose2d | nn.Linear):
            nn.init.normal_(m.weight, 0.0, std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm1d | nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


def expand_features(hs: list[torch.Tensor], repeats: int) -> list[torch.Tensor]:
    """Repeat each scene's encoder maps ``repeats`` times along the batch (scene-major order)."""
    if repeats == 1:
        return hs
    return [h.repeat_interleave(repeats, dim=0) for h in hs]
