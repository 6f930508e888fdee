"""How well the future drivable-floor maps are predicted, four ways, on held-out buildings.

For every ``stride``-th frame t of the test episodes of ``kinds`` with 4 frames after it, the
maps of frames t+1 .. t+4 along the executed commands are predicted

- ``vunet``: FloorNet on VUNet's predicted frames (from frames t-1, t, the measured twist
  between them and the commands),
- ``grid``: FloorNet on the real frames t-1 and t only, its maps moved along VUNet's sampling
  grids and blended with DNet's masks as the frames are (:meth:`VUNet.rollout_with_maps`: a decision
  would segment real frames only),
- ``warp``: FloorNet on the real frame t, reprojected to the poses the commands reach
  (:func:`vunet_gym.models.footprint.warp_floor_map`, a static flat world: people do not move;
  floor the current view does not see counts as not floor),

and compared with the simulator's true floor labels of those frames: IoU of the floor
(probability > 0.5) over the lens circle, pooled over all frames per step k (k = 0: FloorNet on
the real frame t itself). The fourth, ``future`` (the two-frame FloorNet-future, if given),
maps the floor k periods ahead *in frame t's view*; it is compared with the true label of frame
t + k reprojected into frame t's view (:func:`vunet_gym.datasets.readers.future_floor_targets`;
pixels frame t + k does not see are left out), so its IoU is over a different pixel set.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from vunet_gym.datasets.readers import IGNORE, episode_files, future_floor_targets, load_episode
from vunet_gym.envs.constants import CONTROL_PERIOD
from vunet_gym.envs.lens import fisheye_directions
from vunet_gym.models.footprint import warp_floor_map
from vunet_gym.models.images import to_float
from vunet_gym.models.pretrained import FloorNet, VUNet

WAYS = ("vunet", "grid", "warp", "future")


def poses_along(twists: np.ndarray, dt: float = CONTROL_PERIOD) -> np.ndarray:
    """(K, 3) poses [x, y, yaw] after each of the twists (K, 2) held for ``dt`` s in turn, in
    the frame of the start pose (unicycle)."""
    x = y = yaw = 0.0
    out = []
    for v, w in np.asarray(twists, np.float64):
        if abs(w) < 1e-9:
            x, y = x + v * dt * np.cos(yaw), y + v * dt * np.sin(yaw)
        else:
            x += v / w * (np.sin(yaw + w * dt) - np.sin(yaw))
            y -= v / w * (np.cos(yaw + w * dt) - np.cos(yaw))
            yaw += w * dt
        out.append((x, y, yaw))
    return np.array(out)


def future_map_iou(root: str, vunet: VUNet, floornet: FloorNet, kinds: tuple[str, ...],
                   floornet_future: FloorNet | None = None, split: str = "test", steps: int = 4,
                   stride: int = 5, progress: bool = True) -> dict[str, Any]:
    """Per-step IoU of the predicted floor maps, each way (module docstring).

    Returns ``{"frames": n, "real": IoU at k = 0, way: [IoU k=1..steps] for each way}`` (no
    ``"future"`` without ``floornet_future``).
    """
    if floornet_future is not None and floornet_future.steps < steps + 1:
        raise ValueError(f"{steps} steps need a FloorNet-future of >= {steps + 1} maps; this one "
                         f"gives {floornet_future.steps}")
    lens = fisheye_directions(floornet.image_size)[1]
    ways = WAYS if floornet_future is not None else WAYS[:-1]
    sums = {w: np.zeros((steps, 2)) for w in ways} | {"real": np.zeros((1, 2))}
    frames = 0

    def add(way: str, k: int, prob: np.ndarray, truth: np.ndarray, seen: np.ndarray) -> None:
        pred, true = (prob > 0.5) & seen, truth & seen
        sums[way][k] += ((pred & true).sum(), (pred | true).sum())

    for path in tqdm(episode_files(root, kinds, split), desc="floor-map IoU", leave=False,
                     disable=not progress):
        ep = load_episode(path)
        starts = list(range(1, len(ep["images"]) - steps, stride))
        if not starts:
            continue
        frames += len(starts)
        before = [t - 1 for t in starts]
        prev, cur = to_float(ep["images"][before]), to_float(ep["images"][starts])
        prev_twist = torch.from_numpy(ep["odom_twist"][before]).float()
        twists = np.stack([ep["twist"][t:t + steps] for t in starts])
        paths = torch.from_numpy(twists).float()[:, None]
        now = floornet.probabilities(cur)
        pred, grid = vunet.rollout_with_maps(prev, cur, prev_twist, paths,
                                             floornet.probabilities(prev)[:, None], now[:, None])
        future = floornet.probabilities(pred[:, 0].flatten(0, 1)).cpu().numpy()
        future = future.reshape(len(starts), steps, *lens.shape)
        grid = grid[:, 0, :, 0].cpu().numpy()
        now = now.cpu().numpy()
        ahead = None if floornet_future is None else floornet_future.future(
            ep["images"][before], ep["images"][starts], ep["odom_twist"][before])
        for i, t in enumerate(starts):
            add("real", 0, now[i], ep["floor"][t], lens)
            warped = warp_floor_map(now[i], poses_along(twists[i]))
            targets = None if ahead is None else \
                future_floor_targets(ep["floor"], ep["pose"], t, steps + 1)
            for k in range(steps):
                truth = ep["floor"][t + 1 + k]
                add("vunet", k, future[i, k], truth, lens)
                add("grid", k, grid[i, k], truth, lens)
                add("warp", k, warped[k], truth, lens)
                if targets is not None:
                    target = targets[k + 1]
                    add("future", k, ahead[i, k + 1], target == 1, lens & (target != IGNORE))
    iou = {w: (s[:, 0] / np.maximum(s[:, 1], 1)).tolist() for w, s in sums.items()}
    return {"frames": frames, "real": iou.pop("real")[0], **iou}
