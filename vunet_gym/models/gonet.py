"""GONet: traversability from a DCGAN trained on traversable images (original-code.md section 4).

Layer widths are the DCGAN's 64, 128, 256, 512 scaled by ``width / 64``; the images are
``image_size`` px and the feature maps ``image_size / 16`` px (8x8 at 128 px).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from vunet_gym.models.blocks import BN_EPS, depth_for, init_normal

NZ = 100  # latent size of the DCGAN
LSTM_SIZE = 10  # GONet-t: each feature to 10 dims, LSTM(30, 30)

LSTMState = tuple[torch.Tensor, torch.Tensor]
"""GONet-t's (h, c), each (B, 30)."""


def _down(in_ch: int, out_ch: int, bn: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(in_ch, out_ch, 4, 2, 1)]
    if bn:
        layers.append(nn.BatchNorm2d(out_ch, eps=BN_EPS))
    return nn.Sequential(*layers)


class Generator(nn.Module):
    """z (B, 100) -> image (B, 3, S, S), linear output (no tanh), as in the authors' DCGAN."""

    def __init__(self, width: int = 16, image_size: int = 128) -> None:
        super().__init__()
        depth_for(image_size)
        self.base = image_size // 16
        self.top = 8 * width
        self.l0 = nn.Linear(NZ, self.top * self.base**2)
        self.bn0 = nn.BatchNorm1d(self.top * self.base**2, eps=BN_EPS)
        chs = [8 * width, 4 * width, 2 * width, width]
        self.up = nn.ModuleList(
            nn.Sequential(nn.ConvTranspose2d(a, b, 4, 2, 1), nn.BatchNorm2d(b, eps=BN_EPS))
            for a, b in zip(chs[:-1], chs[1:], strict=True)
        )
        self.out = nn.ConvTranspose2d(width, 3, 4, 2, 1)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.bn0(self.l0(z))).reshape(-1, self.top, self.base, self.base)
        for layer in self.up:
            h = F.relu(layer(h))
        return self.out(h)


class InverseGenerator(nn.Module):
    """image (B, 3, S, S) -> z (B, 100): conv ReLU, 3x (conv BN ReLU), linear."""

    def __init__(self, width: int = 16, image_size: int = 128) -> None:
        super().__init__()
        chs = [3, width, 2 * width, 4 * width, 8 * width]
        self.convs = nn.ModuleList(_down(a, b, bn=i > 0) for i, (a, b) in
                                   enumerate(zip(chs[:-1], chs[1:], strict=True)))
        self.l4 = nn.Linear(8 * width * (image_size // 16) ** 2, NZ)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        h = image
        for conv in self.convs:
            h = F.relu(conv(h))
        return self.l4(h.flatten(1))


class Discriminator(nn.Module):
    """DCGAN discriminator: ``features`` (conv ELU, 3x conv BN ELU) -> (B, 8*width, S/16, S/16),
    the map GONet uses; ``logits`` -> (B, 2), class 0 = real, 1 = generated (training only)."""

    def __init__(self, width: int = 16, image_size: int = 128) -> None:
        super().__init__()
        chs = [3, width, 2 * width, 4 * width, 8 * width]
        self.convs = nn.ModuleList(_down(a, b, bn=i > 0) for i, (a, b) in
                                   enumerate(zip(chs[:-1], chs[1:], strict=True)))
        self.l4 = nn.Linear(8 * width * (image_size // 16) ** 2, 2)

    def features(self, image: torch.Tensor) -> torch.Tensor:
        h = image
        for conv in self.convs:
            h = F.elu(conv(h))
        return h

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        return self.l4(features.flatten(1))


class GONetFeatures(NamedTuple):
    """The classifier's inputs for images x, with x_gen = G(invG(x)) and D_f the disc. features.

    residual = |x - x_gen| (B, 3, S, S); dis_diff = |D_f(x) - D_f(x_gen)| and dis_real = D_f(x)
    (B, 8*width, S/16, S/16).
    """

    residual: torch.Tensor
    dis_diff: torch.Tensor
    dis_real: torch.Tensor


class CoreClassifier(nn.Module):
    """GONet's FL: one linear score per feature, then sigmoid(Linear(3 -> 1)) -> p (B,)."""

    def __init__(self, image_numel: int, feature_numel: int) -> None:
        super().__init__()
        self.l_img = nn.Linear(image_numel, 1)
        self.l_dis = nn.Linear(feature_numel, 1)
        self.l_fdis = nn.Linear(feature_numel, 1)
        self.l_fl = nn.Linear(3, 1)

    def forward(self, f: GONetFeatures) -> torch.Tensor:
        scores = torch.cat((self.l_img(f.residual.flatten(1)), self.l_dis(f.dis_diff.flatten(1)),
                            self.l_fdis(f.dis_real.flatten(1))), dim=1)
        return torch.sigmoid(self.l_fl(scores)).squeeze(1)


class TemporalClassifier(nn.Module):
    """GONet-t's FL: each feature -> 10 dims, LSTM(30, 30), Linear(30 -> 1), sigmoid."""

    def __init__(self, image_numel: int, feature_numel: int) -> None:
        super().__init__()
        self.l_img = nn.Linear(image_numel, LSTM_SIZE)
        self.l_dis = nn.Linear(feature_numel, LSTM_SIZE)
        self.l_fdis = nn.Linear(feature_numel, LSTM_SIZE)
        self.lstm = nn.LSTMCell(3 * LSTM_SIZE, 3 * LSTM_SIZE)
        self.l_out = nn.Linear(3 * LSTM_SIZE, 1)

    def forward(
        self, f: GONetFeatures, state: LSTMState | None
    ) -> tuple[torch.Tensor, LSTMState]:
        x = torch.cat((self.l_img(f.residual.flatten(1)), self.l_dis(f.dis_diff.flatten(1)),
                       self.l_fdis(f.dis_real.flatten(1))), dim=1)
        h, c = self.lstm(x, state)
        return torch.sigmoid(self.l_out(h)).squeeze(1), (h, c)


class GONetModel(nn.Module):
    """Generator, inverse generator, discriminator and classifier.

    ``forward(images (B, 3, S, S) in [-1, 1], state)`` -> (p (B,) in (0, 1), 1 = traversable;
    the new LSTM state, or None for the core classifier). With ``temporal`` (GONet-t) the B images
    are one time step of B sequences and ``state`` carries over between calls.
    """

    float32_submodules = ("classifier",)  # run outside autocast, in float32 (see ``forward``)

    def __init__(
        self, width: int = 16, image_size: int = 128, *, temporal: bool = False
    ) -> None:
        super().__init__()
        self.config = {"width": width, "image_size": image_size, "temporal": temporal}
        self.gen = Generator(width, image_size)
        self.invg = InverseGenerator(width, image_size)
        self.dis = Discriminator(width, image_size)
        init_normal(self)
        image_numel = 3 * image_size**2
        feature_numel = 8 * width * (image_size // 16) ** 2
        classifier = TemporalClassifier if temporal else CoreClassifier
        self.classifier = classifier(image_numel, feature_numel)
        self.temporal = temporal

    def features(self, images: torch.Tensor) -> GONetFeatures:
        """The classifier's inputs for (B, 3, S, S) images in [-1, 1], float32."""
        device = images.device.type
        if torch.is_autocast_enabled(device):  # cast once, not in every conv
            images_low = images.to(torch.get_autocast_dtype(device))
        else:
            images_low = images
        regenerated = self.gen(self.invg(images_low))
        both = self.dis.features(torch.cat((images_low, regenerated.to(images_low.dtype))))
        dis_real, dis_gen = both.float().chunk(2)
        residual = (images.float() - regenerated.float()).abs()
        return GONetFeatures(residual, (dis_real - dis_gen).abs(), dis_real)

    def forward(
        self, images: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, LSTMState | None]:
        f = self.features(images)
        with torch.autocast(device_type=images.device.type, enabled=False):
            f = GONetFeatures(*(t.float() for t in f))
            if self.temporal:
                return self.classifier(f, state)
            return self.classifier(f), None
