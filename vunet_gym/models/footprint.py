"""The robot's swept footprint in the front-lens image, from the known camera model, and what a
drivable-floor map says about it. Plain NumPy.

Geometry: the equidistant front lens (:mod:`vunet_gym.envs.lens`) sits ``CAMERA_HEIGHT`` above
the centre of the robot's disc, looking along +x; the floor is the plane z = 0. A twist
[v m/s, omega rad/s] held for one control period moves the disc along a circular arc (unicycle).

- :func:`floor_points`: the floor point (robot frame, metres) each lens pixel sees.
- :func:`swept_masks`: for each twist, the pixels whose floor point the disc (radius
  ``ROBOT_RADIUS`` + ``FOOTPRINT_MARGIN``) covers while driving ``v * dt + LOOKAHEAD`` metres of
  arc, outside the disc it covers now (that floor is under the robot already). Driving on the
  spot or backwards sweeps no floor ahead: an empty mask.
- :func:`footprint_scores`: a map's traversable probability for a footprint: the
  ``QUANTILE``-quantile of its floor probabilities over the mask's pixels (one non-floor pixel
  anywhere in the footprint makes it unsafe; things beside it do not count), 1 for an empty
  mask. The minimum, because an obstacle at the footprint's far end covers few pixels: scored
  on the one-bit label's own footprint, the true floor labels agree with the label on 0.988 of
  the balanced test picks when any non-floor pixel counts and on 0.895 when 1 % may be
  non-floor; FloorNet's maps reach 0.815 / 0.880 (val / test picks) with the minimum against
  0.782 / 0.735 with the 5 % quantile.
- :func:`path_masks`: the footprints of the next periods along a held twist, all placed in the
  current view (a static floor: the view after k periods would see the same floor elsewhere).
- :func:`label_mask`: the pixels of the one-bit label's footprint (the robot's width, from its
  centre to ``LABEL_LOOKAHEAD`` beyond its front edge, straight ahead, from the robot or from a
  pose ahead), so a floor map can be scored on the same question GONet answers.
- :func:`warp_floor_map`: the map seen from the poses a twist sequence reaches, by reprojecting
  the floor (a static, flat world): the geometric counterpart of VUNet's SNet warp;
  :func:`floor_pixels_from` gives its sampling coordinates.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from vunet_gym.envs.constants import (
    CAMERA_HEIGHT,
    CONTROL_PERIOD,
    IMAGE_SIZE,
    LENS_FOV_DEG,
    ROBOT_RADIUS,
)
from vunet_gym.envs.lens import fisheye_directions, project_fisheye

FOOTPRINT_MARGIN = 0.0
"""Metres added to the disc's radius. 0.03 freezes a careful driver beside a wall on the
validation buildings: the one-bit label's rectangle is only 0.02 m wider than the disc, and
FloorNet's maps blur a wall's edge by a pixel or two."""
LOOKAHEAD = 0.10  # metres of arc beyond one period's travel
QUANTILE = 0.0
LABEL_LOOKAHEAD = 0.6  # metres: envs.traversability.LOOKAHEAD, the one-bit label's
_LABEL_MARGIN = 0.02  # metres beside the disc, as the label's
_ARC_STEP = 0.02  # metres between the disc centres sampled along an arc


@functools.lru_cache(maxsize=4)
def floor_points(size: int = IMAGE_SIZE, fov_deg: float = LENS_FOV_DEG,
                 height: float = CAMERA_HEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """((S, S, 2) float64 floor point (x forward, y left) in metres of each pixel's ray, in the
    robot frame; (S, S) bool, True where the ray points down inside the lens circle)."""
    dirs, valid = fisheye_directions(size, fov_deg)
    down = valid & (dirs[..., 2] < -1e-6)
    t = np.where(down, height / np.maximum(-dirs[..., 2], 1e-6), 0.0)
    return dirs[..., :2] * t[..., None], down


def arc_poses(twist: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(n, 3) [x, y, yaw] reached after driving arc ``lengths`` (n,) metres with curvature
    omega / v of ``twist`` (2,) [v m/s, omega rad/s], v > 0, from the origin."""
    v, w = float(twist[0]), float(twist[1])
    kappa = w / v
    s = np.asarray(lengths, np.float64)
    if abs(kappa) < 1e-6:
        return np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=1)
    return np.stack([np.sin(kappa * s) / kappa, (1 - np.cos(kappa * s)) / kappa, kappa * s], 1)


def swept_masks(twists: np.ndarray, dt: float = CONTROL_PERIOD, size: int = IMAGE_SIZE,
                fov_deg: float = LENS_FOV_DEG, lookahead: float = LOOKAHEAD) -> np.ndarray:
    """(N, S, S) bool: the pixels of the floor each twist of ``twists`` (N, 2) sweeps in one
    period of ``dt`` s (module docstring); twists are rounded to 1 mm/s and 1 mrad/s."""
    return path_masks(twists, 1, dt, size, fov_deg, lookahead)[:, 0]


def path_masks(twists: np.ndarray, steps: int, dt: float = CONTROL_PERIOD,
               size: int = IMAGE_SIZE, fov_deg: float = LENS_FOV_DEG,
               lookahead: float | np.ndarray = LOOKAHEAD,
               margin: float | np.ndarray = FOOTPRINT_MARGIN) -> np.ndarray:
    """(N, steps, S, S) bool, in the *current* view: for each twist of ``twists`` (N, 2) held
    from now, the floor the disc (radius ``ROBOT_RADIUS`` + ``margin``) sweeps in period k + 1
    (arc length k v dt .. (k + 1) v dt + ``lookahead``), k = 0 .. steps - 1, outside the disc it
    covers now; ``lookahead`` and ``margin``: metres, one for every twist or (N,) one each. Row
    k = 0 is :func:`swept_masks`; the others are the footprints the views after k periods would
    be asked about, placed where the current view sees that floor. Twists are rounded to 1 mm/s
    and 1 mrad/s."""
    rounded = np.round(np.asarray(twists, np.float64).reshape(-1, 2), 3)
    reach = np.broadcast_to(np.asarray(lookahead, np.float64), (len(rounded),))
    wide = np.broadcast_to(np.asarray(margin, np.float64), (len(rounded),))
    return np.stack([np.stack([_swept_mask(float(v), float(w), dt, k, size, fov_deg, float(la),
                                           float(m))
                               for k in range(steps)])
                     for (v, w), la, m in zip(rounded, reach, wide, strict=True)])


@functools.lru_cache(maxsize=2048)
def _swept_mask(v: float, w: float, dt: float, start: int, size: int, fov_deg: float,
                lookahead: float, margin: float) -> np.ndarray:
    """The floor a disc of radius ``ROBOT_RADIUS`` + ``margin`` sweeps from arc length
    ``start`` v dt to (``start`` + 1) v dt + lookahead."""
    points, down = floor_points(size, fov_deg)
    mask = np.zeros((size, size), bool)
    if v <= 1e-3:
        return mask
    p = points[down]  # (M, 2)
    reach = ROBOT_RADIUS + margin
    first, last = start * v * dt, (start + 1) * v * dt + lookahead
    centres = arc_poses(np.array([v, w]),
                        np.linspace(first, last, int(np.ceil((last - first) / _ARC_STEP)) + 1))
    near = np.zeros(len(p), bool)
    for cx, cy, _ in centres:
        near |= (p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2 <= reach**2
    mask[down] = near & (np.hypot(p[:, 0], p[:, 1]) > ROBOT_RADIUS)
    mask.flags.writeable = False
    return mask


def label_mask(size: int = IMAGE_SIZE, fov_deg: float = LENS_FOV_DEG,
               pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """(S, S) bool: floor of the one-bit label's rectangle ahead of ``pose`` [x, y, yaw] (robot
    frame now; default: the robot itself), outside the disc the robot covers now (module
    docstring)."""
    return _label_mask(size, fov_deg, tuple(round(float(c), 4) for c in pose))


@functools.lru_cache(maxsize=256)
def _label_mask(size: int, fov_deg: float, pose: tuple[float, float, float]) -> np.ndarray:
    points, down = floor_points(size, fov_deg)
    x, y = to_frame(points, np.array(pose))
    inside = (x >= 0) & (x <= ROBOT_RADIUS + LABEL_LOOKAHEAD)
    inside &= np.abs(y) <= ROBOT_RADIUS + _LABEL_MARGIN
    mask = down & inside & (np.hypot(points[..., 0], points[..., 1]) > ROBOT_RADIUS)
    mask.flags.writeable = False
    return mask


def to_frame(points: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of ``points`` (..., 2) in the frame of ``pose`` [x, y, yaw] (all in one frame)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = points[..., 0] - pose[0], points[..., 1] - pose[1]
    return c * dx + s * dy, -s * dx + c * dy


def from_frame(points: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of ``points`` (..., 2), given in the frame of ``pose`` [x, y, yaw], in the frame
    ``pose`` is given in: the inverse of :func:`to_frame`."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    px, py = points[..., 0], points[..., 1]
    return pose[0] + c * px - s * py, pose[1] + s * px + c * py


def relative_pose(origin: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(3,) ``pose`` [x, y, yaw] (world) in the robot frame of ``origin`` [x, y, yaw] (world)."""
    x, y = to_frame(np.asarray(pose[:2], np.float64), np.asarray(origin, np.float64))
    yaw = float(np.arctan2(np.sin(pose[2] - origin[2]), np.cos(pose[2] - origin[2])))
    return np.array([float(x), float(y), yaw])


def footprint_scores(maps: np.ndarray, masks: np.ndarray, quantile: float = QUANTILE) -> np.ndarray:
    """Traversable probability of footprints: ``maps`` (R, K, S, S) floor probabilities in
    [0, 1] (K maps per row), ``masks`` (R, S, S) one footprint per row -> (R, K), the
    ``quantile`` of each map over its row's mask (1 where the mask is empty)."""
    maps = np.asarray(maps, np.float32)
    out = np.ones(maps.shape[:2], np.float32)
    for r, mask in enumerate(masks):
        if mask.any():
            out[r] = np.quantile(maps[r][:, mask], quantile, axis=1)
    return out


def pose_after(twist: np.ndarray, periods: int, dt: float = CONTROL_PERIOD) -> np.ndarray:
    """(3,) [x, y, yaw] after holding ``twist`` [v, omega] for ``periods`` periods of ``dt``."""
    v, w = float(twist[0]), float(twist[1])
    t = periods * dt
    if abs(w) < 1e-9:
        return np.array([v * t, 0.0, 0.0])
    return np.array([v / w * np.sin(w * t), v / w * (1 - np.cos(w * t)), w * t])


def pose_after_twists(twists: np.ndarray, dt: float = CONTROL_PERIOD) -> np.ndarray:
    """(3,) [x, y, yaw] after driving ``twists`` (K, 2) [v, omega], one period of ``dt`` each."""
    pose = np.zeros(3)
    for twist in np.asarray(twists, np.float64).reshape(-1, 2):
        dx, dy, dyaw = pose_after(twist, 1, dt)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        pose = pose + [c * dx - s * dy, s * dx + c * dy, dyaw]
    return pose


def floor_pixels_from(poses: np.ndarray, size: int = IMAGE_SIZE, fov_deg: float = LENS_FOV_DEG,
                      height: float = CAMERA_HEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """((K, S, S, 2) float32 pixel (u, v) in the current view of the floor point that each pixel
    of the view from ``poses`` (K, 3) [x, y, yaw] (robot frame now) sees; (S, S) bool, True
    where that pixel's ray hits the floor at all)."""
    points, down = floor_points(size, fov_deg, height)
    out = np.empty((len(poses), size, size, 2), np.float32)
    for k, pose in enumerate(np.asarray(poses, np.float64)):
        px, py = from_frame(points, pose)
        out[k] = project_fisheye(np.stack([px, py, np.full_like(px, -height)], axis=-1), size,
                                 fov_deg)
    return out, down


def warp_floor_map(floor: np.ndarray, poses: np.ndarray, size: int = IMAGE_SIZE,
                   fov_deg: float = LENS_FOV_DEG, height: float = CAMERA_HEIGHT,
                   unseen: float = 0.0) -> np.ndarray:
    """The floor map (S, S) of the current view reprojected into the views from ``poses``
    (K, 3) [x, y, yaw] (robot frame now): (K, S, S) float32. Pixels whose floor point the
    current view does not see (behind the lens, or not a floor ray) get ``unseen``."""
    uvs, down = floor_pixels_from(poses, size, fov_deg, height)
    c0 = (size - 1) / 2.0
    out = np.full((len(poses), size, size), unseen, np.float32)
    src = np.asarray(floor, np.float32)
    for k, uv in enumerate(uvs):
        inside = down & (np.hypot(uv[..., 0] - c0, uv[..., 1] - c0) <= size / 2.0 - 0.5)
        warped = cv2.remap(src, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=unseen)
        out[k] = np.where(inside, warped, unseen)
    return out
