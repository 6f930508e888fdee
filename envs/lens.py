"""The THETA-S-like front lens: an equidistant fisheye, r = f * theta, with theta the angle from
the optical axis and the lens circle (radius S / 2) at theta = fov / 2 (190 degrees by default).
Plain NumPy (no pybullet), so the learned side can project the floor into the image.

Camera frame: x forward, y left, z up. Pixel (u, v) = (column, row), centres at integers, the
image centre at ((S - 1) / 2, (S - 1) / 2); up at the top, the robot's left on the left.
"""

from __future__ import annotations

import math

import numpy as np

from vunet_gym.envs.constants import IMAGE_SIZE, LENS_FOV_DEG


def fisheye_directions(size: int = IMAGE_SIZE,
                       fov_deg: float = LENS_FOV_DEG) -> tuple[np.ndarray, np.ndarray]:
    """Viewing directions of the front equidistant lens.

    Returns (dirs, valid): dirs (size, size, 3) float64 unit vectors in the camera frame for every
    pixel centre, valid (size, size) bool, True inside the lens circle (theta <= fov / 2).
    """
    c = (size - 1) / 2.0
    v, u = np.mgrid[0:size, 0:size].astype(np.float64)
    a, b = (u - c) / (size / 2.0), (v - c) / (size / 2.0)  # right, down; 1 at the lens circle
    r = np.hypot(a, b)
    theta = r * math.radians(fov_deg) / 2.0
    k = np.sin(theta) / np.maximum(r, 1e-12)
    dirs = np.stack([np.cos(theta), -a * k, -b * k], axis=-1)
    return dirs, r <= 1.0


def project_fisheye(dirs_cam: np.ndarray, size: int = IMAGE_SIZE,
                    fov_deg: float = LENS_FOV_DEG) -> np.ndarray:
    """Pixel coordinates of camera-frame directions in the front lens.

    dirs_cam (..., 3), any length; returns (..., 2) float64 (u, v). Points with theta > fov / 2
    land outside the lens circle (distance > size / 2 from the centre).
    """
    d = np.asarray(dirs_cam, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    theta = np.arccos(np.clip(d[..., 0], -1.0, 1.0))
    lateral = np.hypot(d[..., 1], d[..., 2])
    r = theta / (math.radians(fov_deg) / 2.0) * (size / 2.0) / np.maximum(lateral, 1e-12)
    c = (size - 1) / 2.0
    return np.stack([c - d[..., 1] * r, c - d[..., 2] * r], axis=-1)
