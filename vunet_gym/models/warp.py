"""Bilinear image sampling with the authors' convention (Chainer ``spatial_transformer_sampler``).

The convention (original-code.md section 1.6, checked against Chainer's source):

- ``grid`` is (N, 2, H_out, W_out) in *absolute* normalised coordinates; channel 0 is x (column),
  channel 1 is y (row);
- (-1, -1) is the centre of the top-left pixel and (1, 1) the centre of the bottom-right pixel
  (Chainer: ``u = (u + 1) * (W - 1) / 2`` on the pixel grid), i.e. ``align_corners=True``;
- the image is zero-padded: a point within one pixel outside the image interpolates towards zero,
  a point further out reads exactly zero (Chainer pads one pixel of zeros and clips), i.e.
  ``padding_mode="zeros"``;
- bilinear interpolation only.

So ``F.grid_sample(image, grid.permute(0, 2, 3, 1), mode="bilinear", padding_mode="zeros",
align_corners=True)`` reproduces it; ``tests/test_models.py`` checks this against a NumPy port of
Chainer's forward pass. Sampling always runs in float32: in bfloat16 a coordinate near 1 has a
resolution of 2**-7, about half a pixel at 128 px.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def identity_grid(
    height: int, width: int, device: torch.device | str | None = None
) -> torch.Tensor:
    """The grid that samples every pixel at its own position: (1, 2, H, W) float32 in [-1, 1].

    Channel 0 (x) varies along the width, channel 1 (y) along the height, both from -1 to 1
    inclusive, like the ``mask_x``/``mask_y`` grid of the authors' VUNet node. Computed in
    float64 and rounded once; sampling at it reproduces an image up to float32 arithmetic
    (|error| < 5e-5, i.e. exactly after rounding back to uint8).
    """
    ys = torch.linspace(-1.0, 1.0, height, dtype=torch.float64)
    xs = torch.linspace(-1.0, 1.0, width, dtype=torch.float64)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack((grid_x, grid_y)).unsqueeze(0).to(device=device, dtype=torch.float32)


def sample(image: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Bilinearly sample ``image`` (N, C, H, W) at ``grid`` (N, 2, H', W') -> (N, C, H', W').

    ``grid`` holds absolute coordinates in the convention of the module docstring. Computed in
    float32 (also under autocast); the result is float32.
    """
    if image.ndim != 4 or grid.ndim != 4 or grid.shape[1] != 2:
        raise ValueError(
            f"sample expects image (N, C, H, W) and grid (N, 2, H_out, W_out), got "
            f"{tuple(image.shape)} and {tuple(grid.shape)}"
        )
    with torch.autocast(device_type=image.device.type, enabled=False):
        return F.grid_sample(
            image.float(),
            grid.float().permute(0, 2, 3, 1),
            mode="bilinear",
            padding_mode="zeros",
            align_corners=True,
        )
