"""The previous front-lens frame seen from the current pose: ego-motion compensation through the
floor plane, in torch (so it runs inside a net's forward pass, traced or exported).

The robot drove the measured twist [v m/s, omega rad/s] for one control period between the two
frames (a unicycle arc). Each pixel of the current view whose ray meets the floor z = 0 samples
the previous frame where that floor point was seen; every other pixel samples it along its
rotated direction (a point at infinity). On the floor the aligned frame then equals the current
one, up to occlusion and the people's motion; whatever stands above the floor is misplaced by
the motion parallax: the cue a one-frame net does not have for a box whose colour is the
floor's.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from vunet_gym.envs.constants import CAMERA_HEIGHT, CONTROL_PERIOD, LENS_FOV_DEG
from vunet_gym.envs.lens import fisheye_directions
from vunet_gym.models.warp import sample


class PreviousViewAligner(nn.Module):
    """``forward(prev (N, C, S, S), twist (N, 2)) -> (N, C, S, S)``: ``prev`` resampled into
    the current view (module docstring); zeros where the current view sees what the previous
    lens did not, ``prev`` itself outside the lens circle. No parameters; its ray buffers are
    not saved with a net's weights."""

    def __init__(self, size: int, fov_deg: float = LENS_FOV_DEG,
                 height: float = CAMERA_HEIGHT, dt: float = CONTROL_PERIOD) -> None:
        super().__init__()
        dirs, valid = fisheye_directions(size, fov_deg)
        rays = torch.as_tensor(dirs, dtype=torch.float32)  # (S, S, 3) x forward, y left, z up
        down = torch.as_tensor(valid) & (rays[..., 2] < -1e-6)
        reach = torch.where(down, height / (-rays[..., 2]).clamp_min(1e-6), torch.zeros(()))
        self.register_buffer("rays", rays, persistent=False)
        self.register_buffer("lens", torch.as_tensor(valid), persistent=False)
        self.register_buffer("down", down, persistent=False)
        self.register_buffer("ground", rays[..., :2] * reach[..., None], persistent=False)
        self.size, self.half_fov, self.height, self.dt = size, math.radians(fov_deg) / 2, \
            height, dt

    def grid(self, twist: torch.Tensor) -> torch.Tensor:
        """(N, 2, S, S) sampling grid into the previous frame (``vunet_gym.models.warp``'s
        convention: x then y, in [-1, 1], corners aligned) for ``twist`` (N, 2)."""
        v, w = twist[:, 0, None, None].float(), twist[:, 1, None, None].float()
        yaw = w * self.dt
        straight = w.abs() < 1e-6
        safe = torch.where(straight, torch.ones_like(w), w)
        dx = torch.where(straight, v * self.dt, v / safe * torch.sin(yaw))
        dy = torch.where(straight, torch.zeros_like(v), v / safe * (1 - torch.cos(yaw)))
        c, s = torch.cos(yaw), torch.sin(yaw)
        gx, gy = self.ground[..., 0], self.ground[..., 1]
        rx, ry, rz = self.rays[..., 0], self.rays[..., 1], self.rays[..., 2]
        x = torch.where(self.down, c * gx - s * gy + dx, c * rx - s * ry)
        y = torch.where(self.down, s * gx + c * gy + dy, s * rx + c * ry)
        z = torch.where(self.down, torch.full_like(x, -self.height), rz.expand_as(x))
        norm = torch.sqrt(x * x + y * y + z * z).clamp_min(1e-12)
        theta = torch.acos((x / norm).clamp(-1.0, 1.0))
        lateral = torch.sqrt(y * y + z * z).clamp_min(1e-12)
        r = theta / self.half_fov * (self.size / 2.0) / lateral  # px per unit of y, z
        centre = (self.size - 1) / 2.0
        u, row = centre - y * r, centre - z * r
        return torch.stack((u, row), dim=1) / (self.size - 1) * 2 - 1

    def forward(self, prev: torch.Tensor, twist: torch.Tensor) -> torch.Tensor:
        return torch.where(self.lens, sample(prev, self.grid(twist).to(prev.dtype)), prev)
