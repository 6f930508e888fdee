"""Floor transplants: FloorNet training frames whose floor changes material at a random line.

Buildings give every room its own floor material, so a robot at a doorway sees the next room's
floor past the threshold; such frames are about 3 % of the generated data, and FloorNet learnt
to read an unfamiliar floor beyond a straight edge as "not floor" (docs/experiments.md, sessions
19-20). A transplant makes that case common: pick a random straight line on the ground ahead (robot
frame) and, on one side of it, replace the pixels that are floor in both this frame and a donor frame by
the donor's pixels. All frames share the camera model, so a floor pixel sees the same ground
point (same distance, same texture scale) in every frame: the pasted floor is a real rendering of
another material at the right place, and the label does not change (floor stays floor, the rest
is untouched). A two-frame input takes both of the donor's frames under the mask of the current
one, eroded by ``ERODE_PX`` so that the previous frame's floor edge, a period away, stays inside.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

LINE_RANGE = (0.15, 1.5)  # metres: the line's distance from the robot (the footprints' reach)
ERODE_PX = 2  # pixels the pasted region keeps off any floor edge


def transplant_floor(images: torch.Tensor, floor: torch.Tensor, ground: torch.Tensor,
                     gen: torch.Generator, p: float) -> torch.Tensor:
    """Frames ``images`` (N, C, S, S) (C = 3 per frame, the current frame last) whose floor on
    one side of a random ground line comes, with probability ``p`` each, from another frame of
    the batch (module docstring). ``floor`` (N, S, S) bool: the current frames' drivable floor;
    ``ground`` (S, S, 2): each pixel's floor point (x forward, y left) in metres, zero where the
    ray does not hit the floor. Lines: normal within 90 degrees of straight ahead, distance in
    ``LINE_RANGE``, the far or the near side pasted alike."""
    if images.ndim != 4 or floor.shape != (images.shape[0], *images.shape[-2:]):
        raise ValueError(f"need images (N, C, S, S) and floor (N, S, S); got "
                         f"{tuple(images.shape)}, {tuple(floor.shape)}")
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"transplant probability must be in [0, 1], got {p}")
    n = len(images)
    if n < 2 or p == 0.0:
        return images
    donor = torch.randperm(n, generator=gen)
    angle = (torch.rand(n, generator=gen) - 0.5) * math.pi
    lo, hi = LINE_RANGE
    dist = lo + (hi - lo) * torch.rand(n, generator=gen)
    far = torch.rand(n, generator=gen) < 0.5
    chosen = torch.rand(n, generator=gen) < p
    normal = torch.stack([angle.cos(), angle.sin()], 1).to(ground)
    beyond = torch.einsum("hwc,nc->nhw", ground, normal) > dist.to(ground)[:, None, None]
    side = beyond == far.to(beyond.device)[:, None, None]
    both = (floor & floor[donor]).float()[:, None]
    kept = 1.0 - F.max_pool2d(1.0 - both, 2 * ERODE_PX + 1, 1, ERODE_PX)  # eroded
    mask = (kept[:, 0] > 0.5) & side & chosen.to(floor.device)[:, None, None]
    return torch.where(mask[:, None], images[donor.to(images.device)], images)
