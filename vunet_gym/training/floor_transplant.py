"""Floor transplants: FloorNet training frames whose floor changes material at a random line.

Buildings give every room its own floor material, so a robot at a doorway sees the next room's
floor past the threshold; such frames are about 3 % of the generated data, and FloorNet reads an
unfamiliar floor beyond a straight edge as "not floor". A transplant makes that case common:
pick a random straight line on the ground ahead (robot frame) and, on one side of it, replace
the pixels that are floor in both this frame and a donor frame by the donor's pixels. All frames
share the camera model, so a floor pixel sees the same ground point (same distance, same
texture scale) in every frame: the pasted floor is a real rendering of another material at the
right place, and the label does not change (floor stays floor, the rest is untouched); the
region keeps ``ERODE_PX`` off any floor edge.

A two-frame input (previous, current) must keep the floor's motion: the net tells floor from the
rest partly by how it moves under the measured twist. So the previous frame's pasted pixels are
the donor's *current* floor reprojected through this sample's own motion (the ground point each
previous-frame pixel sees, moved into the current view), not the donor's previous frame.

No shipped model uses it (their cards record ``transplant`` 0): it is the ``--transplant``
option of ``vunet-gym train floornet`` / ``floornet-future`` (:mod:`vunet_gym.training.recipes`,
tested in ``tests/test_floornet.py``), kept for the doorway case the shipped FloorNets still
read as an edge; on the validation buildings it does not yet beat the shipped recipe.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from vunet_gym.models.footprint import floor_pixels_from, pose_after, relative_pose

LINE_RANGE = (0.15, 1.5)  # metres: the line's distance from the robot (the footprints' reach)
ERODE_PX = 2  # pixels the pasted region keeps off any floor edge


def previous_view_grid(twists: np.ndarray, size: int) -> np.ndarray:
    """(N, S, S, 2) ``grid_sample`` coordinates (align_corners=True) in the current view of the
    floor point each previous-view pixel sees, the robot having driven ``twists`` (N, 2) [v m/s,
    omega rad/s] for one control period in between; pixels whose ray misses the floor map
    outside the image (to 2)."""
    before = [relative_pose(pose_after(twist, 1), np.zeros(3)) for twist in twists]
    uv, down = floor_pixels_from(np.array(before).reshape(-1, 3), size)
    return np.where(down[..., None], uv / (size - 1) * 2.0 - 1.0, 2.0).astype(np.float32)


def transplant_floor(images: torch.Tensor, floor: torch.Tensor, ground: torch.Tensor,
                     gen: torch.Generator, p: float, twist: torch.Tensor | None = None
                     ) -> torch.Tensor:
    """Frames ``images`` (N, 3, S, S), or (N, 6, S, S) previous and current with the measured
    ``twist`` (N, 2) between them, whose floor on one side of a random ground line comes, with
    probability ``p`` each, from another frame of the batch (module docstring). ``floor`` (N, S,
    S) bool: the current frames' drivable floor; ``ground`` (S, S, 2): each pixel's floor point
    (x forward, y left) in metres, zero where the ray does not hit the floor. Lines: normal
    within 90 degrees of straight ahead, distance in ``LINE_RANGE``, either side pasted."""
    if images.ndim != 4 or images.shape[1] not in (3, 6) or \
            floor.shape != (images.shape[0], *images.shape[-2:]):
        raise ValueError(f"need images (N, 3 or 6, S, S) and floor (N, S, S); got "
                         f"{tuple(images.shape)}, {tuple(floor.shape)}")
    if (images.shape[1] == 6) != (twist is not None):
        raise ValueError("two frames (6 channels) need the twist between them, one frame none")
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
    pasted = images[donor.to(images.device), -3:]
    current = torch.where(mask[:, None], pasted, images[:, -3:])
    if images.shape[1] == 3:
        return current
    grid = torch.from_numpy(previous_view_grid(twist.cpu().numpy(), images.shape[-1]))
    grid = grid.to(images.device)
    seen = F.grid_sample(mask[:, None].float(), grid, mode="nearest", align_corners=True)
    moved = F.grid_sample(pasted, grid, mode="bilinear", align_corners=True)
    previous = torch.where(seen > 0.5, moved, images[:, :3])
    return torch.cat([previous, current], 1)
