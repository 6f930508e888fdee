"""DNet (U-net+S+M): dynamic-object motion from two same-viewpoint images (original-code.md 2)."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from vunet_gym.models.blocks import Decoder, Encoder, init_normal
from vunet_gym.models.warp import identity_grid, sample


class DNetParts(NamedTuple):
    """DNet's intermediate representation, all float32 (B, ., S, S).

    ``weight_prev``/``weight_cur`` are the softmax masks (they sum to 1 per pixel); without the
    merge ("+M") they are None and ``image`` is ``sampled_cur``.
    """

    image: torch.Tensor
    sampled_prev: torch.Tensor | None
    sampled_cur: torch.Tensor
    weight_prev: torch.Tensor | None
    weight_cur: torch.Tensor | None


class DNet(nn.Module):
    """[previous-warped, current-warped] (B, 3, S, S) each, in [-1, 1] -> next image (B, 3, S, S).
    Inputs may carry maps after their RGB, (B, 3 + C, S, S): the net sees the RGB, and the maps
    are sampled and blended as the images are.

    The network sees the 6-channel concatenation (previous first) and outputs 6 tanh maps:
    channels 0-1 an offset flow (x, y) for the current image, 2-3 for the previous image, 4 and 5
    the mask logits of previous and current. Each image is sampled at identity grid + its flow,
    the masks are a softmax over the two logits, and the output is their alpha blend. The logits
    are tanh-bounded, so each weight stays in [0.12, 0.88], as in the authors' code.

    Args:
        width, image_size: as for SNet.
        skips: U-net (the paper's DNet); False = the "ED" variant.
        merge: the "+M" (two flows, two masks, blend); False = one flow sampling the current
            image only (the single-image "+S" variants of Table I).
    """

    def __init__(
        self, width: int = 16, image_size: int = 128, *, skips: bool = True, merge: bool = True
    ) -> None:
        super().__init__()
        self.config = {"width": width, "image_size": image_size, "skips": skips, "merge": merge}
        self.encoder = Encoder(6, width, image_size)
        self.decoder = Decoder(
            self.encoder.channels, 6 if merge else 2, skips=skips, dropout_layers=3
        )
        self.merge = merge
        init_normal(self, 0.02)
        for outer in (self.encoder.c0, self.decoder.head):  # EncoderD/DecoderD top-level init
            nn.init.normal_(outer.weight, 0.0, 0.01)
        self.register_buffer("grid", identity_grid(image_size, image_size), persistent=False)

    def parts(self, prev: torch.Tensor, cur: torch.Tensor) -> DNetParts:
        """All intermediate maps; ``forward`` returns only ``.image``."""
        out = self.decoder(self.encoder(torch.cat((prev[:, :3], cur[:, :3]), dim=1)))
        sampled_cur = sample(cur, self.grid + out[:, 0:2])
        if not self.merge:
            return DNetParts(sampled_cur, None, sampled_cur, None, None)
        sampled_prev = sample(prev, self.grid + out[:, 2:4])
        weights = torch.softmax(out[:, 4:6], dim=1)
        weight_prev, weight_cur = weights[:, 0:1], weights[:, 1:2]
        image = sampled_cur * weight_cur + sampled_prev * weight_prev
        return DNetParts(image, sampled_prev, sampled_cur, weight_prev, weight_cur)

    def forward(self, prev: torch.Tensor, cur: torch.Tensor) -> torch.Tensor:
        return self.parts(prev, cur).image
