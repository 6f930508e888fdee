"""FloorNet: a small U-net that maps a front-lens frame to its drivable-floor probabilities.

(B, 3, S, S) in [-1, 1] -> (B, S, S) logits. The future variant (``frames=2``, ``steps=H+1``)
takes the previous and the current frame, (B, 6, S, S), and the measured twist between them,
(B, 2) [v m/s, omega rad/s] (two constant channels, scaled by the robot's limits, so that the
net can tell its own motion from the people's), and returns (B, H + 1, S, S) logits: map k is
the floor that will be drivable k control periods from now, in the *current* view's pixels.
The robot's own next motion is not an input: it is geometry, applied to the maps afterwards
(:mod:`vunet_gym.models.footprint`), so one pass serves every candidate path.

Four stride-2 levels (``width`` x 1, 2, 4, 8 channels, 3x3 convolutions, BatchNorm, ReLU) and
a decoder with skip connections that stops at half resolution; the logits are upsampled
bilinearly to S. With ``full_res`` the decoder goes one level further: the half-resolution
features, upsampled, meet the input itself (frames and twist planes) in two 3x3 layers of
``width // 2`` channels at S, so that the map's edges are placed from the pixels rather than
interpolated (one half-resolution pixel spans 4-5 cm of floor at 0.8 m).

With ``aligned`` (two frames) the previous frame is first resampled into the current view
through the floor plane by the measured twist (:class:`~vunet_gym.models.ego_motion.
PreviousViewAligner`): floor pixels then agree between the frames, and anything above the floor
shows its motion parallax.

With ``people`` the head has a second set of ``steps`` maps: the pixels whose floor lies in a
person's disc (k periods ahead, as the floor maps). The forward pass returns the logits of
"floor and no person there", ``sigmoid(floor) * (1 - sigmoid(person))``, so every consumer of
the maps reads people more cautiously than walls, without the floor maps drawing every edge
early; :meth:`FloorNetModel.parts` returns the two sets apart, for training.
:meth:`FloorNetModel.start_from` copies a trained net's weights into a new one (fine-tuning), a
people head the source lacks starting at "no person anywhere".
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vunet_gym.envs.constants import V_MAX, W_MAX
from vunet_gym.models.ego_motion import PreviousViewAligner


def _block(in_ch: int, out_ch: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False),
                         nn.BatchNorm2d(out_ch), nn.ReLU(inplace=True))


PERSON_START_LOGIT = -6.0  # a new people head's bias: sigmoid 0.0025, so free ~ floor at start


def free_logits(floor: torch.Tensor, person: torch.Tensor) -> torch.Tensor:
    """logit(q), q = sigmoid(``floor``) * (1 - sigmoid(``person``)): "floor, and no person's
    disc on it", of two logit tensors of one shape."""
    log_q = (F.logsigmoid(floor) + F.logsigmoid(-person)).clamp_max(-1e-6)
    return log_q - torch.log(-torch.expm1(log_q))


class FloorNetModel(nn.Module):
    """Drivable-floor logits of front-lens frames (module docstring).

    Args:
        width: channels of the first level.
        image_size: S, a multiple of 16.
        frames: input frames, 1 (the current one) or 2 (previous and current, with the twist).
        steps: output maps, 1 (now) or H + 1 (now and 1 .. H periods ahead).
        full_res: decode to S with the input as the last skip (module docstring).
        people: a second set of maps for people's discs (module docstring).
        aligned: two frames: the previous one resampled into the current view first (module
            docstring).
    """

    def __init__(self, width: int = 16, image_size: int = 128, frames: int = 1,
                 steps: int = 1, full_res: bool = False, people: bool = False,
                 aligned: bool = False) -> None:
        super().__init__()
        if image_size % 16:
            raise ValueError(f"image_size must be a multiple of 16, got {image_size}")
        if frames not in (1, 2) or steps < 1:
            raise ValueError(f"need frames 1 or 2 and steps >= 1, got {frames}, {steps}")
        self.config = {"width": width, "image_size": image_size}
        if (frames, steps) != (1, 1):
            self.config |= {"frames": frames, "steps": steps}
        if full_res:
            self.config["full_res"] = True
        if people:
            self.config["people"] = True
        if aligned and frames != 2:
            raise ValueError("aligned needs frames=2 (it resamples the previous frame)")
        if aligned:
            self.config["aligned"] = True
        self.frames, self.steps, self.people = frames, steps, people
        self.aligner = PreviousViewAligner(image_size) if aligned else None
        chs = [width, 2 * width, 4 * width, 8 * width]
        in_ch = 3 * frames + (2 if frames > 1 else 0)
        self.down = nn.ModuleList([_block(in_ch, chs[0], 2)] + [
            nn.Sequential(_block(chs[i - 1], chs[i], 2), _block(chs[i], chs[i], 1))
            for i in range(1, 4)])
        self.up = nn.ModuleList(_block(chs[i + 1] + chs[i], chs[i], 1) for i in range(3))
        self.full = nn.Sequential(_block(chs[0] + in_ch, width // 2, 1),
                                  _block(width // 2, width // 2, 1)) if full_res else None
        self.head = nn.Conv2d(width // 2 if full_res else chs[0], steps * (2 if people else 1), 1)

    def start_from(self, source: FloorNetModel) -> None:
        """Copy ``source``'s weights and BatchNorm statistics into this net, which must match it
        but for a people head ``source`` lacks (that head's maps then start with zero weights and
        bias ``PERSON_START_LOGIT``, so the combined maps start as ``source``'s floor maps) and
        for ``aligned`` (no weights of its own). ValueError naming what differs."""
        mine, theirs = dict(self.config), dict(source.config)
        mine.pop("aligned", None), theirs.pop("aligned", None)
        if mine.pop("people", False) < theirs.pop("people", False) or mine != theirs:
            raise ValueError(f"cannot start a FloorNet {self.config} from one {source.config}: "
                             "only a people head or the alignment may be added")
        state = source.state_dict()
        if self.people and not source.people:
            for key in ("head.weight", "head.bias"):
                new = torch.zeros_like(self.state_dict()[key])
                if key == "head.bias":
                    new[self.steps:] = PERSON_START_LOGIT
                new[:self.steps] = state[key]
                state[key] = new
        self.load_state_dict(state)

    def forward(self, x: torch.Tensor, twist: torch.Tensor | None = None) -> torch.Tensor:
        """Logits (B, S, S) for ``steps`` 1, else (B, steps, S, S), of frames ``x``
        (B, 3 * frames, S, S) and, for two frames, the measured ``twist`` (B, 2); with
        ``people``, of floor with no person's disc on it."""
        floor, person = self.parts(x, twist)
        if person is not None:
            floor = free_logits(floor, person)
        return floor[:, 0] if self.steps == 1 else floor

    def parts(self, x: torch.Tensor,
              twist: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The floor logits and, with ``people``, the person-disc logits (else None), each
        (B, steps, S, S) float32, of the inputs of :meth:`forward`."""
        if self.frames > 1:
            if twist is None:
                raise ValueError("a two-frame FloorNet needs the measured twist (B, 2)")
            if self.aligner is not None:
                x = torch.cat((self.aligner(x[:, :3], twist), x[:, 3:]), dim=1)
            scale = twist.new_tensor([V_MAX, W_MAX])
            planes = (twist / scale)[:, :, None, None].expand(-1, -1, *x.shape[-2:])
            x = torch.cat((x, planes.to(x.dtype)), dim=1)
        skips = []
        h = x
        for layer in self.down:
            h = layer(h)
            skips.append(h)
        for i in (2, 1, 0):
            h = F.interpolate(h, size=skips[i].shape[-2:], mode="bilinear", align_corners=False)
            h = self.up[i](torch.cat((h, skips[i]), dim=1))
        if self.full is None:
            logits = F.interpolate(self.head(h), size=x.shape[-2:], mode="bilinear",
                                   align_corners=False)
        else:
            h = F.interpolate(h, size=x.shape[-2:], mode="bilinear", align_corners=False)
            logits = self.head(self.full(torch.cat((h, x), dim=1)))
        logits = logits.float()
        return (logits[:, :self.steps], logits[:, self.steps:]) if self.people else (logits, None)
