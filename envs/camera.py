"""THETA-S-like 360 camera and Kinect-like depth camera, rendered from shared cube faces.

Frames and conventions
----------------------
- World: z up, metres. The camera sits at ``position`` with heading ``yaw`` (radians, 0 = +x,
  counter-clockwise positive) and looks horizontally.
- Camera frame: x forward, y left, z up. Directions are unit vectors in this frame.
- Images: row 0 at the top, column 0 at the left, uint8 RGB. Pixel coordinates ``(u, v)`` =
  (column, row) with pixel centres at integers (OpenCV's convention), so the centre of an
  S x S image is ((S - 1) / 2, (S - 1) / 2).

Views (``VIEWS``)
-----------------
- ``fisheye`` (S, S, 3): front lens of an equidistant fisheye, r = f * theta with theta the
  angle from the optical axis (+x) and the lens-circle radius S / 2 at theta = fov / 2. Up at
  the top, the robot's left on the image's left, black outside the lens circle.
- ``equirect`` (H, 2H, 3): 360 panorama. Column centre = forward, longitude increasing to the
  right (towards the robot's right); row 0 = latitude +90 (straight up).
- ``dual_fisheye`` (S, 2S, 3): front lens on the left half, back lens on the right half. The back
  lens is a normal upright photo taken looking backward: the left of the back image is the
  robot's right, its centre is straight behind.
- ``fisheye_range`` (S, S) float32 metres: for every front-lens pixel, the distance along its
  ray to the first surface (0 outside the lens circle), nearest-sampled from the z-buffer of
  the same cube-face renders as the colour views (no extra render): what the floor labels of
  :mod:`vunet_gym.envs.traversability` are made from.
- ``depth`` (h, w) float32 metres: forward pinhole, z-depth (distance along +x, not ray length),
  0 where invalid (outside the valid range, no surface, or a random dropout). Noise is Gaussian
  with sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2 m (Kinect v1 axial noise, Nguyen et al. 2012),
  drawn from the camera's own ``np.random.default_rng(seed)``, so a given seed and call sequence
  gives identical noise.

Every ``render`` call renders, with pybullet's TinyRenderer, only the cube-face sub-rectangles
(asymmetric frusta) that the requested views sample, packs them into one atlas and produces each
view with one ``cv2.remap`` from tables precomputed per distinct set of views. The depth camera
samples the front face at its own (finer) pixel density, so it has its own face render.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import pybullet

from vunet_gym.envs.lens import fisheye_directions, project_fisheye

__all__ = ["VIEWS", "Camera", "fisheye_directions", "project_fisheye", "render_naive_fisheye"]

VIEWS = ("fisheye", "equirect", "dual_fisheye", "depth", "fisheye_range")
_RANGE_VIEW = "fisheye_range"

# Cube faces in the camera frame: (forward, up); image right = forward x up.
_FACES = {
    "front": ((1, 0, 0), (0, 0, 1)),
    "left": ((0, 1, 0), (0, 0, 1)),
    "back": ((-1, 0, 0), (0, 0, 1)),
    "right": ((0, -1, 0), (0, 0, 1)),
    "up": ((0, 0, 1), (-1, 0, 0)),
    "down": ((0, 0, -1), (1, 0, 0)),
}
# Rendered border (whole pixels, so a pinhole view's grid lands on render pixel centres) around
# each needed rectangle, so bilinear taps never leave their own face render.
_MARGIN_PX = 2
_OUTSIDE = -100.0  # remap coordinate that lands outside the atlas, i.e. black / 0
_NEAR, _FAR = 0.05, 30.0  # default clipping planes (metres)


def _equirect_directions(height: int) -> np.ndarray:
    """(H, 2H, 3) camera-frame directions of the panorama's pixel centres."""
    v, u = np.mgrid[0:height, 0 : 2 * height].astype(np.float64)
    lon = ((u + 0.5) / (2 * height) - 0.5) * 2.0 * math.pi  # + towards the robot's right
    lat = (0.5 - (v + 0.5) / height) * math.pi
    return np.stack([np.cos(lat) * np.cos(lon), -np.cos(lat) * np.sin(lon), np.sin(lat)], -1)


def _dual_fisheye_directions(size: int, fov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(S, 2S, 3) directions and validity: front lens left, back lens (rotated 180 deg) right."""
    front, valid = fisheye_directions(size, fov_deg)
    back = front * np.array([-1.0, -1.0, 1.0])
    return np.concatenate([front, back], axis=1), np.concatenate([valid, valid], axis=1)


def _depth_directions(width: int, height: int, hfov_deg: float, vfov_deg: float) -> np.ndarray:
    """(h, w, 3) pinhole ray directions (not normalised, x = 1) of the depth camera."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    s = ((u + 0.5) / width * 2.0 - 1.0) * math.tan(math.radians(hfov_deg) / 2.0)
    t = (1.0 - (v + 0.5) / height * 2.0) * math.tan(math.radians(vfov_deg) / 2.0)
    return np.stack([np.ones_like(s), -s, t], axis=-1)


@dataclass(frozen=True)
class _FaceRender:
    """One pinhole render: a rectangle [s0, s1] x [t0, t1] of a cube face's tangent plane."""

    face: str
    s0: float
    t1: float
    width: int
    height: int
    density: float  # pixels per unit tangent

    @property
    def rect(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top) in tangent units."""
        return (self.s0, self.s0 + self.width / self.density,
                self.t1 - self.height / self.density, self.t1)


def _face_coords(dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cube face index (into _FACES) and tangent coords (s right, t up) of (..., 3) directions."""
    names = list(_FACES)
    axes = np.array([_FACES[n][0] for n in names], dtype=np.float64)  # (6, 3)
    ups = np.array([_FACES[n][1] for n in names], dtype=np.float64)
    rights = np.cross(axes, ups)
    face = np.argmax(dirs @ axes.T, axis=-1)
    depth = np.einsum("...k,...k->...", dirs, axes[face])
    s = np.einsum("...k,...k->...", dirs, rights[face]) / depth
    t = np.einsum("...k,...k->...", dirs, ups[face]) / depth
    return face, s, t


def _needed_renders(dirs: np.ndarray, valid: np.ndarray, density: float) -> list[_FaceRender]:
    """The smallest face rectangles (plus a margin) that contain all valid sample directions."""
    face, s, t = _face_coords(dirs[valid])
    m = _MARGIN_PX / density
    renders = []
    for i, name in enumerate(_FACES):
        sel = face == i
        if not sel.any():
            continue
        s0, s1 = s[sel].min() - m, s[sel].max() + m
        t0, t1 = t[sel].min() - m, t[sel].max() + m
        w, h = math.ceil((s1 - s0) * density), math.ceil((t1 - t0) * density)
        renders.append(_FaceRender(name, s0, t1, w, h, density))
    return renders


def _remap_tables(dirs: np.ndarray, valid: np.ndarray, renders: Sequence[_FaceRender],
                  offsets: Sequence[int], nearest: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Fixed-point cv2.remap tables sampling the atlas (renders stacked at row offsets); nearest
    rounds the coordinates for INTER_NEAREST. Invalid samples point outside the atlas."""
    face, s, t = _face_coords(dirs)
    mx = np.full(dirs.shape[:-1], _OUTSIDE, dtype=np.float32)
    my = mx.copy()
    names = list(_FACES)
    for r, off in zip(renders, offsets, strict=True):
        sel = valid & (face == names.index(r.face))
        mx[sel] = (s[sel] - r.s0) * r.density - 0.5
        my[sel] = (r.t1 - t[sel]) * r.density - 0.5 + off
    return cv2.convertMaps(mx, my, cv2.CV_16SC2, nninterpolation=nearest)


class _Atlas:
    """Face renders stacked vertically into one image, with the remap tables of its views."""

    def __init__(self, renders: Sequence[_FaceRender]):
        self.renders = list(renders)
        ends = np.cumsum([r.height for r in self.renders]).tolist()
        self.offsets = [0] + ends[:-1]  # first atlas row of each render
        self.shape = (ends[-1], max(r.width for r in self.renders))
        self.maps: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}

    def add_view(self, name: str, dirs: np.ndarray, valid: np.ndarray,
                 nearest: bool = False) -> None:
        self.maps[name] = _remap_tables(dirs, valid, self.renders, self.offsets, nearest)


def _face_matrices(r: _FaceRender, position: np.ndarray, yaw: float, near: float,
                   far: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """pybullet (view, projection) matrices of a face render for a camera at position, yaw."""
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    fwd, up = (rot @ np.asarray(v, dtype=np.float64) for v in _FACES[r.face])
    view = pybullet.computeViewMatrix(position.tolist(), (position + fwd).tolist(), up.tolist())
    left, right, bottom, top = (near * x for x in r.rect)
    return view, pybullet.computeProjectionMatrix(left, right, bottom, top, near, far)


def _render_atlas(client_id: int, atlas: _Atlas, position: np.ndarray, yaw: float, near: float,
                  far: float, render_kwargs: dict, colour: bool = True,
                  depth: bool = False) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Render every face of the atlas once: (RGB (rows, cols, 3) uint8 if ``colour``, linear
    z-depth along each face's axis (rows, cols) float32 metres if ``depth``), else None."""
    rgb = np.zeros((*atlas.shape, 3), np.uint8) if colour else None
    z = np.full(atlas.shape, far, np.float32) if depth else None
    for r, off in zip(atlas.renders, atlas.offsets, strict=True):
        view, proj = _face_matrices(r, position, yaw, near, far)
        _, _, px, zbuf, _ = pybullet.getCameraImage(
            r.width, r.height, view, proj, physicsClientId=client_id, **render_kwargs)
        if z is not None:
            zbuf = np.reshape(zbuf, (r.height, r.width))
            z[off : off + r.height, : r.width] = far * near / (far - (far - near) * zbuf)
        if rgb is not None:
            rgb[off : off + r.height, : r.width] = np.reshape(px, (r.height, r.width, 4))[..., :3]
    return rgb, z


def _check_pose(position: Sequence[float], yaw: float) -> np.ndarray:
    pos = np.asarray(position, dtype=np.float64)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise ValueError(f"position must be 3 finite numbers (x, y, z) in metres, got {position!r}")
    if not math.isfinite(yaw):
        raise ValueError(f"yaw must be a finite angle in radians, got {yaw!r}")
    return pos


class Camera:
    """THETA-S-like 360 camera plus a Kinect-like depth camera on one pybullet client.

    Args:
        client_id: pybullet physics client to render from (used on every call).
        fisheye_size: side S of ``fisheye`` and of each lens in ``dual_fisheye`` (pixels).
        fov_deg: field of view of each equidistant lens (degrees).
        equirect_height: H of the (H, 2H) panorama (pixels).
        depth_size: (width, height) of the depth image (pixels); the image is (height, width).
        depth_fov_deg: (horizontal, vertical) depth field of view (degrees, each < 90).
        depth_range: (min, max) valid depth (metres); outside -> 0.
        depth_dropout: probability that a depth pixel is independently set to 0.
        face_size: pixels across a full 90-degree cube face for the colour views; 72 matches the
            fisheye's ~1.5 deg / pixel at the image centre.
        near, far: clipping planes of the face renders (metres); geometry nearer than ``near``
            along a face axis is not seen (can hide the robot's own body).
        light_direction: direction towards the light, world frame, fixed for all faces.
        seed: seed of the depth noise generator ``self.rng``.
    """

    def __init__(self, client_id: int, fisheye_size: int = 128, fov_deg: float = 190.0,
                 equirect_height: int = 128, depth_size: tuple[int, int] = (80, 60),
                 depth_fov_deg: tuple[float, float] = (58.0, 45.0),
                 depth_range: tuple[float, float] = (0.5, 4.5), depth_dropout: float = 0.03,
                 face_size: int = 72, near: float = _NEAR, far: float = _FAR,
                 light_direction: tuple[float, float, float] = (0.4, 0.25, 1.0), seed: int = 0):
        if not 0.0 < fov_deg < 360.0:
            raise ValueError(f"fov_deg must be in (0, 360) degrees, got {fov_deg}")
        if not all(0.0 < f < 90.0 for f in depth_fov_deg):
            raise ValueError(f"depth_fov_deg must be two angles in (0, 90), got {depth_fov_deg}")
        if not 0.0 < near < far:
            raise ValueError(f"need 0 < near < far (metres), got near={near}, far={far}")
        self.client_id = client_id
        self.fisheye_size, self.fov_deg = fisheye_size, fov_deg
        self.equirect_height = equirect_height
        self.depth_size, self.depth_fov_deg = tuple(depth_size), tuple(depth_fov_deg)
        self.depth_range, self.depth_dropout = depth_range, depth_dropout
        self.face_size, self.near, self.far = face_size, near, far
        self.rng = np.random.default_rng(seed)
        self._render_kwargs = dict(
            renderer=pybullet.ER_TINY_RENDERER, flags=pybullet.ER_NO_SEGMENTATION_MASK, shadow=0,
            lightDirection=list(light_direction), lightAmbientCoeff=0.6,
            lightDiffuseCoeff=0.45, lightSpecularCoeff=0.0)
        self._atlases: dict[tuple[str, ...], tuple[_Atlas | None, _Atlas | None]] = {}

    def set_lighting(self, direction: tuple[float, float, float], ambient: float,
                     diffuse: float) -> None:
        """Light the following renders from ``direction`` (towards the light, world frame)
        with TinyRenderer's ambient and diffuse coefficients."""
        self._render_kwargs.update(lightDirection=list(direction), lightAmbientCoeff=ambient,
                                   lightDiffuseCoeff=diffuse)

    def _view_samples(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        if name in ("fisheye", _RANGE_VIEW):
            return fisheye_directions(self.fisheye_size, self.fov_deg)
        if name == "dual_fisheye":
            return _dual_fisheye_directions(self.fisheye_size, self.fov_deg)
        if name == "equirect":
            dirs = _equirect_directions(self.equirect_height)
        else:
            dirs = _depth_directions(*self.depth_size, *self.depth_fov_deg)
        return dirs, np.ones(dirs.shape[:-1], bool)

    def _plan(self, views: tuple[str, ...]) -> tuple[_Atlas | None, _Atlas | None]:
        """(colour atlas, depth atlas) for a sorted tuple of view names, built once and cached."""
        if views not in self._atlases:
            samples = {v: self._view_samples(v) for v in views}
            colour = [v for v in views if v != "depth"]
            rgb_atlas = depth_atlas = None
            if colour:
                dirs = np.concatenate([samples[v][0].reshape(-1, 3) for v in colour])
                valid = np.concatenate([samples[v][1].ravel() for v in colour])
                rgb_atlas = _Atlas(_needed_renders(dirs, valid, self.face_size / 2.0))
                for v in colour:
                    rgb_atlas.add_view(v, *samples[v], nearest=v == _RANGE_VIEW)
            if "depth" in views:
                w = self.depth_size[0]
                density = w / 2.0 / math.tan(math.radians(self.depth_fov_deg[0]) / 2.0)
                depth_atlas = _Atlas(_needed_renders(*samples["depth"], density))
                depth_atlas.add_view("depth", *samples["depth"], nearest=True)
            self._atlases[views] = (rgb_atlas, depth_atlas)
        return self._atlases[views]

    def render(self, position: Sequence[float], yaw: float,
               views: Sequence[str] = ("fisheye",)) -> dict[str, np.ndarray]:
        """Render the requested views for a camera at position (x, y, z) m with heading yaw rad.

        Returns {view name: image}, shapes and dtypes as in the module docstring.
        """
        bad = [v for v in views if v not in VIEWS]
        if bad or not views:
            raise ValueError(f"views must be a non-empty subset of {VIEWS}, got {tuple(views)!r}")
        pos = _check_pose(position, yaw)
        rgb_atlas, depth_atlas = self._plan(tuple(sorted(set(views))))
        out: dict[str, np.ndarray] = {}
        if rgb_atlas is not None:
            ranged = _RANGE_VIEW in rgb_atlas.maps
            rgb, z = _render_atlas(self.client_id, rgb_atlas, pos, yaw, self.near, self.far,
                                   self._render_kwargs, colour=len(rgb_atlas.maps) > ranged,
                                   depth=ranged)
            for name, (m1, m2) in rgb_atlas.maps.items():
                if name == _RANGE_VIEW:
                    out[name] = cv2.remap(z, m1, m2, cv2.INTER_NEAREST,
                                          borderMode=cv2.BORDER_CONSTANT,
                                          borderValue=0) * _ray_scale(self.fisheye_size,
                                                                      self.fov_deg)
                else:
                    out[name] = cv2.remap(rgb, m1, m2, cv2.INTER_LINEAR,
                                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if depth_atlas is not None:
            _, z = _render_atlas(self.client_id, depth_atlas, pos, yaw, self.near, self.far,
                                 self._render_kwargs, colour=False, depth=True)
            m1, m2 = depth_atlas.maps["depth"]
            out["depth"] = self._kinect(cv2.remap(z, m1, m2, cv2.INTER_NEAREST,
                                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0))
        return {v: out[v] for v in views}

    def _kinect(self, z: np.ndarray) -> np.ndarray:
        """Kinect v1-like noise, range limits and dropouts on a true z-depth image (metres)."""
        sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
        noisy = z + sigma * self.rng.standard_normal(z.shape)
        lo, hi = self.depth_range
        keep = (z >= lo) & (z <= hi) & (self.rng.random(z.shape) >= self.depth_dropout)
        return np.where(keep, noisy, 0.0).astype(np.float32)


@lru_cache(maxsize=4)
def _ray_scale(size: int, fov_deg: float) -> np.ndarray:
    """(S, S) float32: ray length per unit face z-depth of each front-lens pixel (1 / the cosine
    between its ray and its cube face's axis; 0 outside the lens circle)."""
    dirs, valid = fisheye_directions(size, fov_deg)
    face, _, _ = _face_coords(dirs)
    axes = np.array([_FACES[n][0] for n in _FACES], np.float64)
    cos = np.einsum("...k,...k->...", dirs, axes[face])
    return np.where(valid, 1.0 / cos, 0.0).astype(np.float32)


@lru_cache(maxsize=4)
def _naive_atlas(size: int, fov_deg: float, face_px: int) -> _Atlas:
    """All six full cube faces at face_px pixels, with the fisheye's remap tables."""
    m = _MARGIN_PX * 2.0 / face_px
    full = [_FaceRender(name, -1.0 - m, 1.0 + m, face_px, face_px, face_px / (2.0 + 2.0 * m))
            for name in _FACES]
    atlas = _Atlas(full)
    atlas.add_view("fisheye", *fisheye_directions(size, fov_deg))
    return atlas


def render_naive_fisheye(client_id: int, position: Sequence[float], yaw: float, size: int = 128,
                         fov_deg: float = 190.0) -> np.ndarray:
    """Baseline for benchmarks: six 128-px cube faces with getCameraImage's default settings.

    Returns the (size, size, 3) uint8 front-lens fisheye, remapped as ``Camera`` does.
    """
    atlas = _naive_atlas(size, fov_deg, 128)
    rgb, _ = _render_atlas(client_id, atlas, _check_pose(position, yaw), yaw, _NEAR, _FAR, {})
    m1, m2 = atlas.maps["fisheye"]
    return cv2.remap(rgb, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
