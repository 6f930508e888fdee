"""Procedural, seeded surface textures for walls, floors, ceilings and furniture.

pybullet's TinyRenderer only loads textures from image files, so each texture is drawn with numpy
and cached as a PNG in the per-user cache (:func:`vunet_gym.files.cache_dir`), keyed by its
parameters, written atomically and checked against the drawing whenever it is used.
A texture tile covers ``TILE_M`` metres of surface; meshes use UVs in metres / ``TILE_M``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np

from vunet_gym.files import cache_dir
from vunet_gym.media import write_png

PATTERNS = ("plaster", "brick", "panels", "tiles", "wood", "carpet", "concrete")
TILE_M = 1.0
_SIZE = 64


@dataclass(frozen=True)
class Material:
    """A surface look: a pattern name, a base RGB colour in [0, 1] and a pattern seed."""

    pattern: str
    rgb: tuple[float, float, float]
    seed: int

    def key(self) -> str:
        text = f"{self.pattern}-{np.round(self.rgb, 3).tolist()}-{self.seed}"
        return hashlib.sha1(text.encode()).hexdigest()[:16]


def _pattern(pattern: str, rng: np.random.Generator) -> np.ndarray:
    """(64, 64) float32 brightness factor around 1 for one pattern tile."""
    s = _SIZE
    noise = cv2.GaussianBlur(rng.normal(0.0, 1.0, (s, s)).astype(np.float32), (0, 0), 2.5)
    yy, xx = np.mgrid[0:s, 0:s]
    if pattern == "plaster":
        f = 1.0 + 0.06 * noise
    elif pattern == "brick":
        rows = yy // 8
        offset = (rows % 2) * 8
        mortar = ((yy % 8) == 0) | (((xx + offset) % 16) == 0)
        f = np.where(mortar, 0.55, 1.0 + 0.05 * noise)
    elif pattern == "panels":
        f = np.where((xx % 16) < 2, 0.6, 1.0 + 0.04 * noise) * (1.0 - 0.15 * (yy > 40))
    elif pattern == "tiles":
        grout = ((xx % 32) < 2) | ((yy % 32) < 2)
        checker = ((xx // 32 + yy // 32) % 2) * 0.12
        f = np.where(grout, 0.5, 0.94 + checker + 0.03 * noise)
    elif pattern == "wood":
        grain = 0.08 * np.sin(yy * 0.9 + 3.0 * noise) + 0.05 * noise
        f = np.where((yy % 16) == 0, 0.6, 1.0 + grain)
    elif pattern == "carpet":
        f = 1.0 + 0.1 * noise
    elif pattern == "concrete":  # coarse blotches, fine speckle and a few cast joints
        blotch = cv2.GaussianBlur(rng.normal(0.0, 1.0, (s, s)).astype(np.float32), (0, 0), 8.0)
        speckle = rng.normal(0.0, 0.04, (s, s))
        f = np.where((xx % 64 == 0) | (yy % 64 == 0), 0.7, 1.0 + 0.5 * blotch + speckle)
    else:
        raise ValueError(f"unknown texture pattern {pattern!r}; valid: {PATTERNS}")
    return np.asarray(f, np.float32)


def texture_image(material: Material) -> np.ndarray:
    """(64, 64, 3) uint8 RGB image of ``material``, deterministic in its fields."""
    rng = np.random.default_rng(material.seed)
    factor = _pattern(material.pattern, rng)[..., None]
    rgb = np.asarray(material.rgb, np.float32)[None, None, :]
    return np.clip(factor * rgb * 255.0, 0, 255).astype(np.uint8)


def texture_file(material: Material) -> str:
    """Path of the cached PNG for ``material``. A file already there is used only if it decodes
    to exactly the drawing; otherwise (missing, corrupt, swapped) it is redrawn atomically.
    Raises OSError if the cache cannot be written."""
    path = cache_dir("textures") / f"{material.key()}.png"
    image = texture_image(material)
    cached = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None
    if cached is not None and np.array_equal(cached, cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        return str(path)
    write_png(path, image)
    return str(path)


def random_material(rng: np.random.Generator, patterns: tuple[str, ...]) -> Material:
    """Draw a material with a pattern from ``patterns`` and a muted random colour."""
    pattern = str(rng.choice(patterns))
    hue = rng.uniform(0, 180)
    sat = rng.uniform(20, 140)
    val = rng.uniform(110, 240)
    hsv = np.array([[[hue, sat, val]]], np.uint8)
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0] / 255.0
    return Material(pattern, tuple(float(c) for c in rgb), int(rng.integers(0, 2**31)))
