"""How well the future drivable-floor maps are predicted, two ways, on held-out buildings.

For every ``stride``-th frame t of the test episodes of ``kinds`` with 4 frames after it, the
maps of frames t+1 .. t+4 along the executed commands are predicted

- ``vunet``: FloorNet on VUNet's predicted frames (from frames t-1, t, the measured twist
  between them and the commands), and
- ``warp``: FloorNet on the real frame t, reprojected to the poses the commands reach
  (:func:`vunet_gym.models.footprint.warp_floor_map`, a static flat world: people do not move;
  floor the current view does not see counts as not floor),

and compared with the simulator's true floor labels of those frames: IoU of the floor
(probability > 0.5) over the lens circle, pooled over all frames per step k (k = 0: FloorNet on
the real frame t itself).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from vunet_gym.datasets.readers import episode_files, load_episode
from vunet_gym.envs.constants import CONTROL_PERIOD
from vunet_gym.envs.lens import fisheye_directions
from vunet_gym.models.footprint import warp_floor_map
from vunet_gym.models.images import to_float
from vunet_gym.models.pretrained import FloorNet, VUNet

WAYS = ("vunet", "warp")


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
                   split: str = "test", steps: int = 4, stride: int = 5,
                   progress: bool = True) -> dict[str, Any]:
    """Per-step IoU of the predicted floor maps, both ways (module docstring).

    Returns ``{"frames": n, "real": IoU at k = 0, "vunet": [IoU k=1..steps], "warp": [...]}``.
    """
    lens = fisheye_directions(floornet.image_size)[1]
    sums = {w: np.zeros((steps, 2)) for w in WAYS} | {"real": np.zeros((1, 2))}
    frames = 0

    def add(way: str, k: int, prob: np.ndarray, truth: np.ndarray) -> None:
        pred, true = (prob > 0.5) & lens, truth & lens
        sums[way][k] += ((pred & true).sum(), (pred | true).sum())

    for path in tqdm(episode_files(root, kinds, split), desc="floor-map IoU", leave=False,
                     disable=not progress):
        ep = load_episode(path)
        starts = list(range(1, len(ep["images"]) - steps, stride))
        if not starts:
            continue
        frames += len(starts)
        prev = to_float(ep["images"][[t - 1 for t in starts]])
        cur = to_float(ep["images"][starts])
        prev_twist = torch.from_numpy(ep["odom_twist"][[t - 1 for t in starts]]).float()
        twists = np.stack([ep["twist"][t:t + steps] for t in starts])
        pred = vunet.rollout(prev, cur, prev_twist, torch.from_numpy(twists).float()[:, None])
        future = floornet.probabilities(pred[:, 0].flatten(0, 1)).cpu().numpy()
        future = future.reshape(len(starts), steps, *lens.shape)
        now = floornet.probabilities(cur).cpu().numpy()
        for i, t in enumerate(starts):
            add("real", 0, now[i], ep["floor"][t])
            warped = warp_floor_map(now[i], poses_along(twists[i]))
            for k in range(steps):
                truth = ep["floor"][t + 1 + k]
                add("vunet", k, future[i, k], truth)
                add("warp", k, warped[k], truth)
    iou = {w: (s[:, 0] / np.maximum(s[:, 1], 1)).tolist() for w, s in sums.items()}
    return {"frames": frames, "real": iou["real"][0], "vunet": iou["vunet"],
            "warp": iou["warp"]}
