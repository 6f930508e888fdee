"""SNet (ED+S): ego-motion view synthesis from one image and a twist (original-code.md section 1).

The same class holds the SNet-variant baselines of Table II: ``skips`` turns the encoder-decoder
into a U-net, ``sampling=False`` makes the decoder generate RGB pixels instead of a sampling grid.
"""

from __future__ import annotations

import torch
from torch import nn

from vunet_gym.models.blocks import Decoder, Encoder, expand_features, init_normal
from vunet_gym.models.warp import sample


class SNet(nn.Module):
    """Image (B, 3, S, S) in [-1, 1] + twist (B, 2) [v m/s, omega rad/s] -> the image seen after
    executing the twist for one step, (B, 3, S, S) float32.

    The twist enters as two extra channels of the 1x1 code, in raw physical units. With
    ``sampling`` the decoder's 2-channel tanh output is used directly as *absolute* sampling
    coordinates (no identity grid added, as in the authors' code).

    Args:
        width: channels of the first encoder level (64 = the paper).
        image_size: S, a power of two >= 16 (128 = the paper).
        skips: U-net skip connections (and pix2pix's dropout in the first 3 up-layers).
        sampling: output a grid and sample the input (the "+S"); else output RGB.
    """

    def __init__(
        self, width: int = 16, image_size: int = 128, *, skips: bool = False, sampling: bool = True
    ) -> None:
        super().__init__()
        self.config = {"width": width, "image_size": image_size, "skips": skips,
                       "sampling": sampling}
        self.encoder = Encoder(3, width, image_size)
        self.decoder = Decoder(
            self.encoder.channels, 2 if sampling else 3, skips=skips, extra_ch=2,
            dropout_layers=3 if skips else 0,
        )
        self.sampling = sampling
        init_normal(self)

    def encode(self, image: torch.Tensor) -> list[torch.Tensor]:
        """Encoder maps of (B, 3, S, S) images; the last is the (B, 8*width, 1, 1) code."""
        return self.encoder(image)

    def raw(self, features: list[torch.Tensor], twist: torch.Tensor) -> torch.Tensor:
        """The decoder's tanh output for B scenes' ``features`` under R twists each: (B*R, 2,
        S, S) absolute sampling grid (x, y) with ``sampling``, else (B*R, 3, S, S) RGB.

        ``twist`` is (B*R, 2), scene-major (the R twists of scene 0 first).
        """
        scenes = features[-1].shape[0]
        repeats, rest = divmod(twist.shape[0], scenes)
        if rest or twist.ndim != 2 or twist.shape[1] != 2:
            raise ValueError(f"twist must be (B*R, 2) for B={scenes} images, got "
                             f"{tuple(twist.shape)}")
        return self.decoder(expand_features(features, repeats), twist[:, :, None, None])

    def decode(
        self, features: list[torch.Tensor], image: torch.Tensor, twist: torch.Tensor
    ) -> torch.Tensor:
        """Decode B scenes' ``features`` (from ``encode(image)``) under R twists each -> (B*R,
        3, S, S) float32; ``twist`` as for ``raw``. Encoding once and decoding many twists
        shares the encoder work."""
        out = self.raw(features, twist)
        if not self.sampling:
            return out
        return sample(image.repeat_interleave(twist.shape[0] // image.shape[0], dim=0), out)

    def forward(self, image: torch.Tensor, twist: torch.Tensor) -> torch.Tensor:
        """``image`` (B, 3 + C, S, S) may carry C maps after its RGB: the net sees the RGB, the
        grid samples every channel."""
        return self.decode(self.encode(image[:, :3]), image, twist)
