"""Procedural indoor buildings from a seed (a seed is a "location").

A :class:`BuildingPlan` is pure geometry (numpy, no pybullet): rooms from a binary space partition
of a rectangular floor plan, optionally a corridor, one doorway in every partition wall (so every
room is reachable), furniture as boxes, and drop-offs (ledges / stairwells: rectangular holes in the
floor) so the robot can fall as well as collide. :mod:`vunet_gym.envs.scene` puts a plan into a
pybullet client.

Frames: world x/y in metres on the floor plane z = 0, the building spans [0, width] x [0, depth].
The plan also holds an occupancy grid (``GRID_RES`` metres per cell, row = y, column = x) used for
ground-truth traversability, free-space sampling and the top-down map.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from vunet_gym.envs.textures import PATTERNS, Material, random_material

GRID_RES = 0.05
FREE, OBSTACLE, DROP = 0, 1, 2
ROBOT_HEIGHT = 0.50
WALL_THICKNESS = 0.10
_SNAP = 0.5
_MIN_ROOM = 2.5
_DOOR_CLEAR = 0.9


@dataclass(frozen=True)
class Box:
    """A solid box: centre (x, y, z) and half extents in metres, yaw in rad, material index."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    yaw: float
    material: int
    kind: str

    def footprint(self) -> np.ndarray:
        """(4, 2) corners of the box's floor footprint, counter-clockwise."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        hx, hy = self.half[0], self.half[1]
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return local @ np.array([[c, s], [-s, c]]) + np.array(self.center[:2])

    def blocks_robot(self) -> bool:
        """True when the box reaches into the robot's height band above the floor."""
        bottom = self.center[2] - self.half[2]
        return bottom < ROBOT_HEIGHT and self.center[2] + self.half[2] > 0.02


@dataclass(frozen=True)
class Drop:
    """A drop-off: the floor is missing over [x0, x1] x [y0, y1]; ``steps`` > 0 is a stairwell."""

    x0: float
    y0: float
    x1: float
    y1: float
    depth: float
    steps: int


@dataclass(frozen=True)
class Room:
    """An axis-aligned floor region with its own floor material."""

    x0: float
    y0: float
    x1: float
    y1: float
    floor_material: int


@dataclass(frozen=True)
class Light:
    """TinyRenderer's lighting of a building: the direction towards the light (world frame)
    and the ambient and diffuse coefficients."""

    direction: tuple[float, float, float]
    ambient: float
    diffuse: float


DEFAULT_LIGHT = Light((0.4, 0.25, 1.0), 0.6, 0.45)
LOOKS = ("default", "varied")
"""How a building's surfaces look (``generate_building``): "default", the evaluation's world; or
"varied", for training data: the same geometry, but every room's floor, every wall piece and
every furniture piece drawn from every pattern (so walls may look like floors and floors like
walls, and a doorway's two floors rarely match), rugs on some floors, and its own lighting."""


@dataclass
class BuildingPlan:
    """Everything needed to build, query and draw one building."""

    seed: int
    width: float
    depth: float
    wall_height: float
    rooms: list[Room]
    boxes: list[Box]
    drops: list[Drop]
    materials: list[Material]
    ceiling_material: int
    pit_material: int
    grid: np.ndarray = field(repr=False)
    clearance: np.ndarray = field(repr=False)
    rugs: list[Room] = field(default_factory=list)  # floor patches over rooms (varied looks)
    light: Light = field(default_factory=lambda: DEFAULT_LIGHT)
    _free: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False,
                                                              compare=False)

    def cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid (row, col) indices of world points (N, 2), clipped to the grid."""
        idx = np.floor(np.asarray(points, np.float64) / GRID_RES).astype(np.int64)
        rows = np.clip(idx[:, 1], 0, self.grid.shape[0] - 1)
        cols = np.clip(idx[:, 0], 0, self.grid.shape[1] - 1)
        return rows, cols

    def cell_values(self, points: np.ndarray) -> np.ndarray:
        """Occupancy (FREE / OBSTACLE / DROP) at world points (N, 2); outside = OBSTACLE."""
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        rows, cols = self.cells(pts)
        values = self.grid[rows, cols].copy()
        outside = (pts[:, 0] < 0) | (pts[:, 1] < 0) | (pts[:, 0] >= self.width)
        outside |= pts[:, 1] >= self.depth
        values[outside] = OBSTACLE
        return values

    def free_clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance in metres from points (N, 2) to the nearest obstacle or drop-off."""
        rows, cols = self.cells(np.asarray(points, np.float64).reshape(-1, 2))
        return self.clearance[rows, cols]

    def room_at(self, xy: np.ndarray) -> int:
        """Index into ``rooms`` of the room whose rectangle holds the point ``xy`` (2,) [m],
        else -1."""
        for i, r in enumerate(self.rooms):
            if r.x0 <= xy[0] < r.x1 and r.y0 <= xy[1] < r.y1:
                return i
        return -1

    def sample_free(self, rng: np.random.Generator, clearance: float) -> np.ndarray:
        """A uniformly drawn point (2,) at least ``clearance`` m from obstacles and drop-offs."""
        if clearance not in self._free:  # the free cells of each clearance, found once
            self._free[clearance] = np.nonzero(self.clearance >= clearance)
        rows, cols = self._free[clearance]
        if rows.size == 0:
            raise ValueError(f"building {self.seed} has no free cell with clearance {clearance} m")
        i = int(rng.integers(rows.size))
        jitter = rng.uniform(0.0, GRID_RES, 2)
        return np.array([cols[i] * GRID_RES + jitter[0], rows[i] * GRID_RES + jitter[1]])

    def segments(self) -> np.ndarray:
        """(N, 2, 2) outline segments of every box footprint and drop-off, for the crowd model."""
        polys = [b.footprint() for b in self.boxes]
        polys += [np.array([[d.x0, d.y0], [d.x1, d.y0], [d.x1, d.y1], [d.x0, d.y1]])
                  for d in self.drops]
        return np.concatenate([np.stack([p, np.roll(p, -1, axis=0)], axis=1) for p in polys])


class _Layout:
    """Mutable state while generating one plan."""

    def __init__(self, seed: int | list[int]) -> None:
        self.rng = np.random.default_rng(seed)
        self.materials: list[Material] = []
        self.boxes: list[Box] = []
        self.rooms: list[Room] = []
        self.doors: list[tuple[np.ndarray, float]] = []  # (centre xy, width)

    def material(self, patterns: tuple[str, ...], darken: float = 1.0) -> int:
        m = random_material(self.rng, patterns)
        if darken != 1.0:
            m = Material(m.pattern, tuple(c * darken for c in m.rgb), m.seed)
        self.materials.append(m)
        return len(self.materials) - 1

    def snap(self, lo: float, hi: float) -> float | None:
        """A random coordinate in [lo, hi] on the 0.5 m grid, or None if the range is empty."""
        choices = np.arange(np.ceil(lo / _SNAP), np.floor(hi / _SNAP) + 1) * _SNAP
        return float(self.rng.choice(choices)) if choices.size else None

    def wall(self, axis: int, at: float, lo: float, hi: float, height: float, mat: int,
             doors: int) -> None:
        """A wall on line ``axis``-coordinate = ``at`` from lo to hi, with ``doors`` doorways."""
        gaps = []
        for _ in range(doors):
            w = float(self.rng.uniform(0.9, 1.5))
            if hi - lo < w + 0.6:
                break
            c = float(self.rng.uniform(lo + 0.3 + w / 2, hi - 0.3 - w / 2))
            if all(abs(c - g) > (w + gw) / 2 + 0.3 for g, gw in gaps):
                gaps.append((c, w))
        edges = [lo] + [e for c, w in sorted(gaps) for e in (c - w / 2, c + w / 2)] + [hi]
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a < 0.05:
                continue
            mid, half = (a + b) / 2, (b - a) / 2 + WALL_THICKNESS / 2
            center = (at, mid) if axis == 0 else (mid, at)
            halves = (WALL_THICKNESS / 2, half) if axis == 0 else (half, WALL_THICKNESS / 2)
            self.boxes.append(Box((*center, height / 2), (*halves, height / 2), 0.0, mat, "wall"))
        for c, w in gaps:
            self.doors.append((np.array((at, c) if axis == 0 else (c, at)), w))

    def near_door(self, axis: int, at: float, lo: float, hi: float) -> bool:
        """True if a wall at ``at`` across [lo, hi] would end within a doorway."""
        for centre, w in self.doors:
            if lo - 0.1 <= centre[1 - axis] <= hi + 0.1 and abs(centre[axis] - at) < w / 2 + 0.4:
                return True
        return False


def _partition(lay: _Layout, rect: tuple[float, float, float, float], depth: int,
               height: float, wall_mats: list[int], floor_patterns: tuple[str, ...]) -> None:
    """Recursively split ``rect`` into rooms, adding walls with one doorway each."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    big = max(w, h) > 2 * _MIN_ROOM
    if depth >= 4 or not big or (depth >= 1 and lay.rng.random() < 0.25):
        lay.rooms.append(Room(x0, y0, x1, y1, lay.material(floor_patterns)))
        return
    axis = 0 if w >= h else 1  # 0: wall at constant x
    lo, hi = (x0, x1) if axis == 0 else (y0, y1)
    span = (y0, y1) if axis == 0 else (x0, x1)
    corridor = depth == 0 and lay.rng.random() < 0.5 and (hi - lo) > 2 * _MIN_ROOM + 2.0
    cw = float(lay.rng.choice([1.5, 2.0])) if corridor else 0.0
    for _ in range(10):
        at = lay.snap(lo + _MIN_ROOM, hi - _MIN_ROOM - cw)
        if at is None:
            break
        if lay.near_door(axis, at, *span) or lay.near_door(axis, at + cw, *span):
            continue
        mat = int(lay.rng.choice(wall_mats))
        lay.wall(axis, at, *span, height, mat, doors=1 + int(corridor and lay.rng.random() < 0.6))
        if corridor:
            lay.wall(axis, at + cw, *span, height, mat, doors=1 + int(lay.rng.random() < 0.6))
            c = (at, y0, at + cw, y1) if axis == 0 else (x0, at, x1, at + cw)
            lay.rooms.append(Room(*c, lay.material(floor_patterns)))
        first = (x0, y0, at, y1) if axis == 0 else (x0, y0, x1, at)
        second = (at + cw, y0, x1, y1) if axis == 0 else (x0, at + cw, x1, y1)
        for sub in (first, second):
            _partition(lay, sub, depth + 1, height, wall_mats, floor_patterns)
        return
    lay.rooms.append(Room(x0, y0, x1, y1, lay.material(floor_patterns)))


_FURNITURE = ("table", "chair", "cabinet", "box", "shelf", "sofa")


def _furniture(lay: _Layout, kind: str, mat: int) -> list[Box]:
    """Boxes of one furniture piece centred at the origin, facing +x."""
    r = lay.rng
    if kind == "table":
        lx, ly, top = r.uniform(0.35, 0.8), r.uniform(0.3, 0.45), 0.72
        legs = [Box((sx * (lx - 0.04), sy * (ly - 0.04), top / 2), (0.025, 0.025, top / 2), 0.0,
                    mat, kind) for sx in (-1, 1) for sy in (-1, 1)]
        return legs + [Box((0.0, 0.0, top - 0.02), (lx, ly, 0.02), 0.0, mat, kind)]
    if kind == "chair":
        seat = 0.45
        legs = [Box((sx * 0.19, sy * 0.19, seat / 2), (0.02, 0.02, seat / 2), 0.0, mat, kind)
                for sx in (-1, 1) for sy in (-1, 1)]
        return legs + [Box((0.0, 0.0, seat), (0.22, 0.22, 0.025), 0.0, mat, kind),
                       Box((-0.2, 0.0, 0.7), (0.02, 0.22, 0.22), 0.0, mat, kind)]
    if kind == "shelf":
        lx, ly, hz = r.uniform(0.15, 0.22), r.uniform(0.4, 0.8), r.uniform(0.5, 0.9)
        return [Box((0.0, 0.0, hz), (lx, ly, hz), 0.0, mat, kind)]
    if kind == "sofa":
        lx, ly = 0.45, r.uniform(0.7, 1.0)
        return [Box((0.0, 0.0, 0.22), (lx, ly, 0.22), 0.0, mat, kind),
                Box((-lx + 0.1, 0.0, 0.45), (0.1, ly, 0.45), 0.0, mat, kind)]
    size = (r.uniform(0.2, 0.6), r.uniform(0.2, 0.4), r.uniform(0.15, 0.6))
    if kind == "box":
        size = (r.uniform(0.15, 0.35), r.uniform(0.15, 0.35), r.uniform(0.1, 0.3))
    return [Box((0.0, 0.0, size[2]), size, 0.0, mat, kind)]


def _place(parts: list[Box], x: float, y: float, yaw: float) -> list[Box]:
    c, s = np.cos(yaw), np.sin(yaw)
    return [Box((x + c * b.center[0] - s * b.center[1], y + s * b.center[0] + c * b.center[1],
                 b.center[2]), b.half, b.yaw + yaw, b.material, b.kind) for b in parts]


def _rasterize(width: float, depth: float, boxes: list[Box], drops: list[Drop]) -> np.ndarray:
    """(rows, cols) uint8 occupancy grid: FREE, OBSTACLE (robot-height boxes) or DROP."""
    grid = np.zeros((int(np.ceil(depth / GRID_RES)), int(np.ceil(width / GRID_RES))), np.uint8)
    for b in boxes:
        if b.blocks_robot():
            poly = np.round(b.footprint() / GRID_RES - 0.5).astype(np.int32)
            cv2.fillConvexPoly(grid, poly, OBSTACLE)
    for d in drops:
        r0, r1 = int(round(d.y0 / GRID_RES)), int(round(d.y1 / GRID_RES))
        c0, c1 = int(round(d.x0 / GRID_RES)), int(round(d.x1 / GRID_RES))
        grid[r0:r1, c0:c1] = DROP
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OBSTACLE
    return grid


def _clearance(grid: np.ndarray) -> np.ndarray:
    """Metres from each cell to the nearest non-free cell."""
    dist = cv2.distanceTransform((grid == FREE).astype(np.uint8), cv2.DIST_L2, 5)
    return dist.astype(np.float32) * GRID_RES


def _add_drops(lay: _Layout, width: float, depth: float) -> list[Drop]:
    """0-2 drop-offs in rooms, clear of doorways and furniture-free at creation."""
    drops: list[Drop] = []
    for _ in range(int(lay.rng.choice([0, 1, 1, 2, 2]))):
        room = lay.rooms[int(lay.rng.integers(len(lay.rooms)))]
        sx, sy = lay.rng.uniform(0.8, 1.8, 2)
        if room.x1 - room.x0 < sx + 1.2 or room.y1 - room.y0 < sy + 1.2:
            continue
        x0 = float(lay.rng.uniform(room.x0 + 0.05, room.x1 - sx - 0.05))
        y0 = float(lay.rng.uniform(room.y0 + 0.05, room.y1 - sy - 0.05))
        d = Drop(x0, y0, x0 + sx, y0 + sy, float(lay.rng.uniform(0.5, 1.0)),
                 int(lay.rng.choice([0, 3])))
        near = any(d.x0 - _DOOR_CLEAR < c[0] < d.x1 + _DOOR_CLEAR
                   and d.y0 - _DOOR_CLEAR < c[1] < d.y1 + _DOOR_CLEAR for c, _ in lay.doors)
        if not near and all(d.x1 < o.x0 or o.x1 < d.x0 or d.y1 < o.y0 or o.y1 < d.y0
                            for o in drops):
            drops.append(d)
    return drops


def _add_furniture(lay: _Layout, width: float, depth: float, drops: list[Drop]) -> None:
    """Place furniture in every room, clear of doorways, drop-offs and each other."""
    mats = [lay.material(("wood", "plaster", "panels", "carpet")) for _ in range(4)]
    keep_out = _rasterize(width, depth, lay.boxes, drops)
    for c, _ in lay.doors:
        r0, c0 = np.floor((c[::-1] - _DOOR_CLEAR) / GRID_RES).astype(int)
        r1, c1 = np.ceil((c[::-1] + _DOOR_CLEAR) / GRID_RES).astype(int)
        keep_out[max(r0, 0):r1, max(c0, 0):c1] = OBSTACLE
    for room in lay.rooms:
        area = (room.x1 - room.x0) * (room.y1 - room.y0)
        for _ in range(int(lay.rng.poisson(area / 4.0))):
            kind = str(lay.rng.choice(_FURNITURE))
            parts = _furniture(lay, kind, int(lay.rng.choice(mats)))
            yaw = float(lay.rng.choice([0.0, np.pi / 2, np.pi, -np.pi / 2, lay.rng.uniform(-3, 3)]))
            x = float(lay.rng.uniform(room.x0 + 0.4, room.x1 - 0.4))
            y = float(lay.rng.uniform(room.y0 + 0.4, room.y1 - 0.4))
            placed = _place(parts, x, y, yaw)
            test = np.zeros_like(keep_out)
            for b in placed:
                poly = np.round(b.footprint() / GRID_RES - 0.5).astype(np.int32)
                cv2.fillConvexPoly(test, poly, 1)
            grown = cv2.dilate(test, np.ones((7, 7), np.uint8))  # keep 15 cm apart
            if not np.any(grown & (keep_out != FREE)):
                lay.boxes.extend(placed)
                keep_out |= test


def generate_building(seed: int, looks: str = "default") -> BuildingPlan:
    """Generate the building for location ``seed`` (deterministic in ``seed`` and ``looks``,
    one of ``LOOKS``; the geometry depends on ``seed`` alone)."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"building seed must be a non-negative int, got {seed!r}")
    if looks not in LOOKS:
        raise ValueError(f"looks must be one of {LOOKS}, got {looks!r}")
    lay = _Layout(int(seed))
    width = float(lay.snap(9.0, 15.0))
    depth = float(lay.snap(7.0, 11.0))
    height = float(lay.rng.uniform(2.4, 3.0))
    outer = lay.material(("plaster", "brick", "panels"))
    wall_mats = [lay.material(("plaster", "brick", "panels", "tiles")) for _ in range(3)]
    floor_patterns = ("tiles", "wood", "carpet", "plaster")
    lay.wall(0, 0.0, 0.0, depth, height, outer, doors=0)
    lay.wall(0, width, 0.0, depth, height, outer, doors=0)
    lay.wall(1, 0.0, 0.0, width, height, outer, doors=0)
    lay.wall(1, depth, 0.0, width, height, outer, doors=0)
    _partition(lay, (0.0, 0.0, width, depth), 0, height, wall_mats, floor_patterns)
    drops = _add_drops(lay, width, depth)
    _add_furniture(lay, width, depth, drops)
    ceiling = lay.material(("plaster", "tiles"))
    pit = lay.material(("plaster", "tiles", "carpet"), darken=0.45)
    grid = _rasterize(width, depth, lay.boxes, drops)
    plan = BuildingPlan(int(seed), width, depth, height, lay.rooms, lay.boxes, drops,
                        lay.materials, ceiling, pit, grid, _clearance(grid))
    return _vary_looks(plan) if looks == "varied" else plan


def _vary_looks(plan: BuildingPlan) -> BuildingPlan:
    """``plan`` with the "varied" looks of ``LOOKS``, drawn from their own generator (seeded by
    the building), so the geometry and the obstacles are those of the default looks."""
    lay = _Layout([plan.seed, 1])
    lay.materials = list(plan.materials)
    rooms = [replace(r, floor_material=lay.material(PATTERNS)) for r in plan.rooms]
    furniture = {m: lay.material(PATTERNS) for m in sorted({b.material for b in plan.boxes
                                                            if b.kind != "wall"})}
    boxes = [replace(b, material=lay.material(PATTERNS) if b.kind == "wall"
                     else furniture[b.material]) for b in plan.boxes]
    rugs = []
    for r in rooms:
        sx, sy = lay.rng.uniform(0.8, 2.5, 2)
        if lay.rng.random() < 0.4 and r.x1 - r.x0 > sx + 0.4 and r.y1 - r.y0 > sy + 0.4:
            x0 = float(lay.rng.uniform(r.x0 + 0.2, r.x1 - sx - 0.2))
            y0 = float(lay.rng.uniform(r.y0 + 0.2, r.y1 - sy - 0.2))
            rugs.append(Room(x0, y0, x0 + sx, y0 + sy, lay.material(("carpet", "tiles", "wood"))))
    sun = lay.rng.normal(0.0, 1.0, 3)
    sun[2] = abs(sun[2]) + 0.5  # from above
    light = Light(tuple(float(c) for c in sun / np.linalg.norm(sun)),
                  float(lay.rng.uniform(0.45, 0.75)), float(lay.rng.uniform(0.3, 0.6)))
    return replace(plan, rooms=rooms, boxes=boxes, materials=lay.materials, rugs=rugs,
                   light=light, ceiling_material=lay.material(PATTERNS), _free={})
