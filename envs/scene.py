"""Put a :class:`~vunet_gym.envs.building.BuildingPlan` into a pybullet client.

Visuals are merged into one textured triangle mesh per material (UVs in metres / ``TILE_M``, so
textures tile at a constant scale), which keeps TinyRenderer's per-object cost low. Collisions
are one static box per solid box plus an infinite floor plane; their default visuals are made
fully transparent (TinyRenderer skips them), so only the textured meshes are drawn. Drop-offs
are holes in the visual floor with a darker pit (and stairs) below; the floor plane still spans
them, so falling is detected geometrically by the environment (see ``world_env``).
"""

from __future__ import annotations

import ctypes
import sys
from dataclasses import dataclass

import numpy as np
import pybullet as p

from vunet_gym.envs.building import Box, BuildingPlan, Drop
from vunet_gym.envs.textures import TILE_M, texture_file


class _Mesh:
    """Triangle soup with normals and UVs, grown quad by quad."""

    def __init__(self) -> None:
        self.vertices: list[np.ndarray] = []
        self.normals: list[np.ndarray] = []
        self.uvs: list[np.ndarray] = []

    def quad(self, corners: np.ndarray, normal: np.ndarray, uv: np.ndarray) -> None:
        """Add a quad: corners (4, 3) counter-clockwise seen from ``normal``'s side, uv (4, 2)."""
        self.vertices.append(corners)
        self.normals.append(np.repeat(normal[None], 4, axis=0))
        self.uvs.append(uv)

    def create(self, client: int) -> int:
        """Create the pybullet visual shape; returns its id."""
        n = len(self.vertices)
        base = (np.arange(n) * 4)[:, None]
        args = {
            "vertices": np.concatenate(self.vertices).tolist(),
            "indices": (base + np.array([0, 1, 2, 0, 2, 3])).ravel().tolist(),
            "normals": np.concatenate(self.normals).tolist(),
            "uvs": np.concatenate(self.uvs).tolist(),
        }
        lists = [o for v in args.values() for o in (v, *v) if isinstance(o, list)]
        before = _refcounts(lists)
        shape = p.createVisualShape(p.GEOM_MESH, physicsClientId=client, **args)
        _release(lists, before)
        return shape


def _refcounts(objects: list) -> list[int]:
    return [sys.getrefcount(o) for o in objects]


def _release(objects: list, before: list[int]) -> None:
    """Undo references a pybullet call leaked on ``objects`` (pybullet 3.2.7's createVisualShape
    keeps 2-3 references to every list and sub-list passed to it, so each new building's mesh
    lists, ~0.4 MB, would never be freed). Only the increments measured across the call are
    undone: pybullet copies the data and holds no Python references after it returns."""
    for obj, leaked in zip(objects, np.subtract(_refcounts(objects), before), strict=True):
        for _ in range(int(leaked)):
            ctypes.pythonapi.Py_DecRef(ctypes.py_object(obj))


def _rect_quad(x0: float, y0: float, x1: float, y1: float, z: float, up: bool) -> tuple:
    corners = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
    if not up:
        corners = corners[::-1]
    normal = np.array([0.0, 0.0, 1.0 if up else -1.0])
    return corners, normal, corners[:, :2] / TILE_M


def _box_quads(box: Box, skip_bottom: bool) -> list[tuple]:
    """The box's faces as (corners, normal, uv), skipping the bottom face if asked."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    half = np.asarray(box.half)
    quads = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            if axis == 2 and sign < 0 and skip_bottom:
                continue
            u, v = [(1, 2), (2, 0), (0, 1)][axis]
            normal = np.zeros(3)
            normal[axis] = sign
            pts = []
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                q = np.zeros(3)
                q[axis], q[u], q[v] = sign * half[axis], du * half[u], dv * half[v]
                pts.append(q)
            pts = np.array(pts) if sign > 0 else np.array(pts)[::-1]
            uv = np.stack([pts[:, u] + half[u], pts[:, v] + half[v]], axis=1) / TILE_M
            quads.append((pts @ rot.T + np.asarray(box.center), rot @ normal, uv))
    return quads


Rect = tuple[float, float, float, float]  # x0, y0, x1, y1, metres


def _cut(pieces: list[tuple[int, Rect]], hole: Rect) -> list[tuple[int, Rect]]:
    """(material, rect) ``pieces`` minus the rectangle ``hole``."""
    h0, g0, h1, g1 = hole
    out = []
    for mat, (x0, y0, x1, y1) in pieces:
        if h1 <= x0 or x1 <= h0 or g1 <= y0 or y1 <= g0:
            out.append((mat, (x0, y0, x1, y1)))
            continue
        cx0, cx1 = max(x0, h0), min(x1, h1)
        parts = [(x0, y0, cx0, y1), (cx1, y0, x1, y1),
                 (cx0, y0, cx1, max(y0, g0)), (cx0, min(y1, g1), cx1, y1)]
        out += [(mat, q) for q in parts if q[2] - q[0] > 1e-6 and q[3] - q[1] > 1e-6]
    return out


def _floor_rects(plan: BuildingPlan) -> list[tuple[int, Rect]]:
    """(material, rect) floor pieces: every room with its rugs laid in, minus the drop-offs."""
    pieces = [(r.floor_material, (r.x0, r.y0, r.x1, r.y1)) for r in plan.rooms]
    for rug in plan.rugs:
        pieces = _cut(pieces, (rug.x0, rug.y0, rug.x1, rug.y1))
        pieces.append((rug.floor_material, (rug.x0, rug.y0, rug.x1, rug.y1)))
    for d in plan.drops:
        pieces = _cut(pieces, (d.x0, d.y0, d.x1, d.y1))
    return pieces


def _pit_quads(d: Drop) -> list[tuple]:
    """Pit floor, inner walls and stair treads of one drop-off."""
    quads = [_rect_quad(d.x0, d.y0, d.x1, d.y1, -d.depth, up=True)]
    cx, cy = (d.x0 + d.x1) / 2, (d.y0 + d.y1) / 2
    hx, hy = (d.x1 - d.x0) / 2, (d.y1 - d.y0) / 2
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1)):
        half = [hx, hy, d.depth / 2]
        center = [cx, cy, -d.depth / 2]
        center[axis] += sign * (half[axis] + 0.05)
        half[axis] = 0.05
        inner = [q for q in _box_quads(Box(tuple(center), tuple(half), 0.0, 0, "pit"), True)
                 if np.dot(q[1], [cx - center[0], cy - center[1], 0]) > 0]
        quads += inner
    for i in range(d.steps):
        top = -d.depth * (i + 1) / (d.steps + 1)
        w = (d.x1 - d.x0) / (d.steps + 1)
        x0 = d.x0 + i * w
        step = Box((x0 + w / 2, cy, (top - d.depth) / 2), (w / 2, hy, (top + d.depth) / 2), 0.0,
                   0, "stair")
        quads += _box_quads(step, skip_bottom=True)
    return quads


@dataclass
class Scene:
    """pybullet body ids of a built building (floor -1 and no solids when built without
    collision bodies)."""

    floor: int
    solids: list[int]
    visuals: list[int]


def build_scene(plan: BuildingPlan, client: int, collisions: bool = True) -> Scene:
    """Create ``plan``'s visuals in ``client`` (after resetSimulation), and with ``collisions``
    its collision bodies (the dynamic physics needs them; the kinematic one and rendering do
    not: they are invisible, so the pictures are the same either way)."""
    meshes: dict[int, _Mesh] = {}

    def add(mat: int, quad: tuple) -> None:
        meshes.setdefault(mat, _Mesh()).quad(*quad)

    for box in plan.boxes:
        for q in _box_quads(box, skip_bottom=box.center[2] - box.half[2] < 0.01):
            add(box.material, q)
    for mat, rect in _floor_rects(plan):
        add(mat, _rect_quad(*rect, 0.0, up=True))
    add(plan.ceiling_material, _rect_quad(0.0, 0.0, plan.width, plan.depth, plan.wall_height,
                                          up=False))
    for d in plan.drops:
        for q in _pit_quads(d):
            add(plan.pit_material, q)

    visuals = []
    for mat, mesh in meshes.items():
        body = p.createMultiBody(0, -1, mesh.create(client), physicsClientId=client)
        tex = p.loadTexture(texture_file(plan.materials[mat]), physicsClientId=client)
        p.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1],
                            physicsClientId=client)
        visuals.append(body)

    if not collisions:
        return Scene(-1, [], visuals)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    floor = p.createMultiBody(0, plane, -1, physicsClientId=client)
    solids = []
    for box in plan.boxes:
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=box.half, physicsClientId=client)
        orn = p.getQuaternionFromEuler((0.0, 0.0, box.yaw))
        solids.append(p.createMultiBody(0, col, -1, box.center, orn, physicsClientId=client))
    for body in [floor, *solids]:  # hide the default visuals pybullet makes from collisions
        p.changeVisualShape(body, -1, rgbaColor=[1, 1, 1, 0], physicsClientId=client)
    return Scene(floor, solids, visuals)
