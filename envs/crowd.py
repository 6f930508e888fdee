"""A seeded crowd of pedestrians walking on the floor plan (pure numpy, no pybullet).

Model: social force (Helbing & Molnar 1995; the circular/anisotropic form of Helbing, Farkas &
Vicsek 2000), plus hard position constraints. Why social force rather than ORCA: with a handful
of agents it is a few vectorised numpy lines per sub-step (ORCA needs a small linear programme per
agent, awkward and slow in numpy), wall segments enter naturally as a repulsive potential, and it
produces the smooth, curved, slightly "social" paths the DNet has to learn from (ORCA's
velocity-obstacle paths look robotic). Social force alone does not guarantee non-penetration, so
every sub-step ends with a projection: overlapping people are pushed apart and any person closer
than its radius to a wall segment is pushed out of it (walls last, so walls always win).

Geometry and units: metres, seconds, radians; the floor is the world x-y plane; a yaw/heading is
measured from +x, counter-clockwise positive. A person is a disc of radius ``PERSON_RADIUS``
(0.25 m) for collision and traversability purposes; the rendered humanoid (``humanoid.py``) is
only a picture and collides with nothing in the physics.

Obstacles are 2-D segments ``(N, 2, 2)``: every wall, furniture footprint edge and drop-off edge.
People never cross them. The robot (a disc, ``robot_radius``) is given every step; people keep a
wide berth from it and from the stretch of floor it is about to drive over (its position one
second ahead at its current velocity), but the robot does not react to them and there is no hard
constraint against it, so a robot that drives at a person can still hit them (the environment
detects that geometrically, e.g. with :meth:`Crowd.min_gap`).

Scenarios (``scenario=``), chosen per agent:

- ``"wander"``: walk to random goals, each in straight line of sight (with clearance) from where
  the agent stands, so nobody tries to walk through a wall.
- ``"crossing"``: start 1.5-5 m ahead of the robot, 1-3 m beside its heading line, and walk
  perpendicular across its path to 1-3 m on the other side; then pick the next crossing from the
  robot's pose at that time.
- ``"towards"``: start 3-6 m ahead of the robot near its heading line and walk towards and past
  the robot (to 1.5-3 m behind it), then get ahead of it again.
- ``"away"``: start 1.5-4 m ahead of the robot and walk further ahead along its heading.
- ``"mixed"``: each agent draws one of the four above.

Whenever a scenario's start or goal is not feasible (a wall is in the way, no robot pose is
known), the agent falls back to wandering; nothing raises. An agent that moved less than 0.1 m in
3 s takes one random visible goal (a detour) before resuming its scenario; a tiny seeded random
force breaks symmetric deadlocks.

Every random draw comes from the ``rng`` passed in (including the calls to ``sample_free``): the
same seed gives the same trajectories bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["PERSON_RADIUS", "MAX_SPEED", "SCENARIOS", "KINDS", "Crowd"]

PERSON_RADIUS = 0.25
"""Radius (m) of the disc that stands for a person in collision and traversability checks."""
MAX_SPEED = 1.6
"""Hard cap on a person's speed (m/s)."""
KINDS = ("wander", "crossing", "towards", "away")
"""Per-agent behaviours."""
SCENARIOS = (*KINDS, "mixed")
"""Valid values of ``Crowd(scenario=...)``."""

# Social-force parameters (accelerations in m/s^2, ranges in m).
_TAU = 0.5  # relaxation time towards the desired velocity (s)
_A_AGENT, _B_AGENT, _LAMBDA = 3.0, 0.35, 0.35  # person-person repulsion, range, anisotropy
_A_WALL, _B_WALL = 6.0, 0.15  # wall repulsion, range
_A_ROBOT, _B_ROBOT = 8.0, 0.5  # robot repulsion (a wide berth), range
_ROBOT_LOOKAHEAD = 1.0  # s: people avoid the robot's position this far ahead
_WALL_REACH = 1.0  # m: wall forces beyond this gap are ignored
_NOISE = 0.1  # m/s^2 std of the seeded perturbation
_GOAL_TOL = 0.3  # m
_STUCK_DIST, _STUCK_TIME = 0.1, 3.0  # m, s
_N_CANDIDATES = 24  # goal / start candidates tried before falling back


def _point_seg(p: np.ndarray, a: np.ndarray, d: np.ndarray, inv_dd: np.ndarray):
    """Offsets and distances from points ``p`` (K, 2) to segments a + t d, t in [0, 1] (N, 2).

    Returns ``(dx, dy, dist)``, each (K, N): ``(dx, dy) = p - closest point``.
    """
    return _seg_offsets(p[:, 0:1], p[:, 1:2], a[:, 0], a[:, 1], d[:, 0], d[:, 1], inv_dd)


def _seg_offsets(px, py, ax, ay, dx, dy, inv_dd):
    """Element-wise ``(ex, ey, dist)`` from points (px, py) to segments a + t d, t in [0, 1]
    (any broadcastable shapes; ``inv_dd`` = 1 / |d|^2, 0 for a point segment):
    ``(ex, ey) = point - closest point``."""
    apx, apy = px - ax, py - ay
    t = np.minimum(np.maximum((apx * dx + apy * dy) * inv_dd, 0.0), 1.0)
    ex, ey = apx - t * dx, apy - t * dy
    return ex, ey, np.sqrt(ex * ex + ey * ey)


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def _inv_sq(dx, dy):
    dd = dx * dx + dy * dy
    return np.where(dd > 1e-18, 1.0 / np.maximum(dd, 1e-18), 0.0)


def _pair_dist(p0: np.ndarray, p1: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise minimum distance between segments [p0, p1] and [a, b] (broadcastable
    (..., 2) arrays): 0 where they properly intersect."""
    rx, ry = p1[..., 0] - p0[..., 0], p1[..., 1] - p0[..., 1]
    sx, sy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    # proper intersection: the endpoints of each lie on opposite sides of the other
    c1 = _cross(rx, ry, a[..., 0] - p0[..., 0], a[..., 1] - p0[..., 1])
    c2 = _cross(rx, ry, b[..., 0] - p0[..., 0], b[..., 1] - p0[..., 1])
    c3 = _cross(sx, sy, p0[..., 0] - a[..., 0], p0[..., 1] - a[..., 1])
    c4 = _cross(sx, sy, p1[..., 0] - a[..., 0], p1[..., 1] - a[..., 1])
    hit = (c1 * c2 < 0) & (c3 * c4 < 0)
    inv_ss, inv_rr = _inv_sq(sx, sy), _inv_sq(rx, ry)
    dist = np.minimum(
        np.minimum(_seg_offsets(p0[..., 0], p0[..., 1], a[..., 0], a[..., 1], sx, sy, inv_ss)[2],
                   _seg_offsets(p1[..., 0], p1[..., 1], a[..., 0], a[..., 1], sx, sy, inv_ss)[2]),
        np.minimum(_seg_offsets(a[..., 0], a[..., 1], p0[..., 0], p0[..., 1], rx, ry, inv_rr)[2],
                   _seg_offsets(b[..., 0], b[..., 1], p0[..., 0], p0[..., 1], rx, ry, inv_rr)[2]))
    return np.where(hit, 0.0, dist)


def _seg_seg_dist(p0: np.ndarray, p1: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Minimum distance between each path [p0_k, p1_k] (K, 2) and each segment (N, 2, 2): (K, N)."""
    if len(segs) == 0:
        return np.full((len(p0), 0), np.inf)
    return _pair_dist(p0[:, None], p1[:, None], segs[None, :, 0], segs[None, :, 1])


class Crowd:
    """``n`` people walking kinematically among wall segments, seeded by ``rng``.

    Args:
        segments: (N, 2, 2) float obstacle segments in metres (walls, furniture footprint
            edges, drop-off edges); N may be 0.
        sample_free: ``sample_free(rng, clearance) -> (2,)`` returns a free floor point at least
            ``clearance`` metres from every obstacle (drawing only from the given rng).
        rng: the generator every random draw comes from.
        n: number of people (>= 0).
        scenario: one of ``SCENARIOS``.
        robot_pose: the robot's (x, y, yaw) at reset, or None (scenarios then wander).
        robot_radius: robot disc radius (m), used to keep start positions off the robot.
        substep: longest internal integration step (s); ``step(dt)`` takes ceil(dt / substep)
            equal sub-steps (default 0.1: four sub-steps of 1/12 s per 1/3 s control period).
        stride_length: metres walked per walk cycle (scalar or (n,)), sets ``phases``; give it
            the humanoid's ``stride_length`` so the feet do not slide.

    Attributes (read-only views, updated by :meth:`step`):
        positions (n, 2) m, velocities (n, 2) m/s, headings (n,) rad (direction of walking,
        held while standing), phases (n,) in [0, 1) (walk-cycle phase, advances with distance
        walked), goals (n, 2) m, kinds (tuple of per-agent behaviours), time (s).
    """

    def __init__(
        self,
        segments: np.ndarray,
        sample_free: Callable[[np.random.Generator, float], np.ndarray],
        rng: np.random.Generator,
        n: int = 5,
        scenario: str = "wander",
        robot_pose: Sequence[float] | None = None,
        robot_radius: float = 0.18,
        *,
        substep: float = 0.1,
        stride_length: float | Sequence[float] = 1.3,
    ) -> None:
        segs = np.asarray(segments, dtype=np.float64)
        if segs.size == 0:
            segs = np.zeros((0, 2, 2))
        if segs.ndim != 3 or segs.shape[1:] != (2, 2) or not np.all(np.isfinite(segs)):
            raise ValueError(f"segments must be a finite (N, 2, 2) array, got shape {segs.shape}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if not callable(sample_free):
            raise TypeError("sample_free must be callable as sample_free(rng, clearance)")
        if int(n) != n or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        if scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {scenario!r}")
        if not (math.isfinite(substep) and substep > 0):
            raise ValueError(f"substep must be a positive number of seconds, got {substep!r}")
        n = int(n)
        stride = np.broadcast_to(np.asarray(stride_length, dtype=np.float64), (n,)).copy()
        if np.any(~np.isfinite(stride)) or np.any(stride <= 0):
            raise ValueError(f"stride_length must be positive metres, got {stride_length!r}")
        self.n = n
        self.radius = PERSON_RADIUS
        self.scenario = scenario
        self._segs = segs
        self._a = segs[:, 0].copy()
        self._d = segs[:, 1] - segs[:, 0]
        dd = np.einsum("ij,ij->i", self._d, self._d)
        self._inv_dd = np.where(dd > 1e-18, 1.0 / np.maximum(dd, 1e-18), 0.0)
        self._seg_lo = segs.min(axis=1)  # (N, 2) bounding boxes
        self._seg_hi = segs.max(axis=1)
        self._sample_free = sample_free
        self._rng = rng
        self._substep = float(substep)
        self._stride = stride
        self._robot = self._check_pose(robot_pose)
        self._robot_prev = self._robot
        self._robot_vel = np.zeros(2)
        self._robot_radius = float(robot_radius)
        self.time = 0.0
        self._wall_cache: tuple | None = None

        if scenario == "mixed":
            self.kinds = tuple(KINDS[int(k)] for k in rng.integers(0, len(KINDS), size=n))
        else:
            self.kinds = (scenario,) * n
        self._pos = np.zeros((n, 2))
        self._vel = np.zeros((n, 2))
        self._goal = np.zeros((n, 2))
        self._v0 = rng.uniform(0.8, 1.4, size=n)
        self._phase = rng.uniform(0.0, 1.0, size=n)
        self._heading = np.zeros(n)
        self._detour = np.zeros(n, dtype=bool)
        for i in range(n):
            self._pos[i], self._goal[i] = self._spawn(i)
            g = self._goal[i] - self._pos[i]
            dg = math.hypot(g[0], g[1])
            if dg > 1e-9:  # already walking towards the first goal
                self._heading[i] = math.atan2(g[1], g[0])
                self._vel[i] = self._v0[i] * g / dg
        self._anchor = self._pos.copy()
        self._anchor_time = np.zeros(n)

    # ----------------------------------------------------------------------------- public API
    @property
    def positions(self) -> np.ndarray:
        """(n, 2) positions in metres (read-only view)."""
        return self._ro(self._pos)

    @property
    def velocities(self) -> np.ndarray:
        """(n, 2) velocities in m/s (read-only view)."""
        return self._ro(self._vel)

    @property
    def headings(self) -> np.ndarray:
        """(n,) walking direction in rad (world yaw, 0 = +x, CCW)."""
        return self._ro(self._heading)

    @property
    def phases(self) -> np.ndarray:
        """(n,) walk-cycle phase in [0, 1)."""
        return self._ro(self._phase)

    @property
    def goals(self) -> np.ndarray:
        """(n, 2) current goals in metres."""
        return self._ro(self._goal)

    def min_gap(self, xy: Sequence[float], radius: float) -> float:
        """Smallest gap (m) between the disc (xy, radius) and any person's disc; < 0 = overlap.

        ``inf`` when the crowd is empty.
        """
        if self.n == 0:
            return math.inf
        d = np.hypot(*(self._pos - np.asarray(xy, dtype=np.float64)[:2]).T)
        return float(d.min() - radius - self.radius)

    def step(
        self,
        dt: float,
        robot_pose: Sequence[float] | None = None,
        robot_radius: float | None = None,
    ) -> None:
        """Advance the crowd by ``dt`` seconds (sub-stepped) given the robot's (x, y, yaw)."""
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            dt = math.nan
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        if robot_radius is not None:
            self._robot_radius = float(robot_radius)
        if robot_pose is not None:
            pose = self._check_pose(robot_pose)
            if self._robot is not None:
                self._robot_vel = (pose[:2] - self._robot[:2]) / dt
            self._robot_prev, self._robot = self._robot, pose
        if self.n == 0:
            self.time += dt
            return
        k = max(1, math.ceil(dt / self._substep - 1e-9))
        h = dt / k
        start = self._pos.copy()
        # walls that can matter during this step (people move at most MAX_SPEED * dt)
        if len(self._segs):
            dist = _point_seg(self._pos, self._a, self._d, self._inv_dd)[2]
            near = dist.min(axis=0) < self.radius + MAX_SPEED * dt + _WALL_REACH + 0.1
            sub = (self._a[near], self._d[near], self._inv_dd[near], self._segs[near])
        else:
            sub = (self._a, self._d, self._inv_dd, self._segs)
        noise = _NOISE * self._rng.standard_normal((self.n, 2))
        self._wall_cache = None
        for _ in range(k):
            self._substep_once(h, sub, noise)
        self.time += dt
        disp = self._pos - start
        moving = np.hypot(disp[:, 0], disp[:, 1]) > 0.05 * dt
        self._heading = np.where(moving, np.arctan2(disp[:, 1], disp[:, 0]), self._heading)
        # stuck detection: moved < 0.1 m in 3 s -> one random visible goal (a detour)
        moved = np.hypot(*(self._pos - self._anchor).T) >= _STUCK_DIST
        self._anchor[moved] = self._pos[moved]
        self._anchor_time[moved] = self.time
        for i in np.flatnonzero(self.time - self._anchor_time > _STUCK_TIME):
            self._detour[i] = True
            self._goal[i] = self._wander_goal(self._pos[i])
            self._anchor[i] = self._pos[i]
            self._anchor_time[i] = self.time

    # ----------------------------------------------------------------------------- dynamics
    def _substep_once(self, h: float, sub: tuple, noise: np.ndarray) -> None:
        r = self.radius
        pos, vel = self._pos, self._vel
        px, py = pos[:, 0], pos[:, 1]
        gx, gy = self._goal[:, 0] - px, self._goal[:, 1] - py
        dg = np.sqrt(gx * gx + gy * gy)
        inv = np.where(dg > 1e-9, 1.0 / np.maximum(dg, 1e-9), 0.0)
        ex, ey = gx * inv, gy * inv
        fx = (self._v0 * ex - vel[:, 0]) / _TAU + noise[:, 0]
        fy = (self._v0 * ey - vel[:, 1]) / _TAU + noise[:, 1]
        # person-person repulsion, weaker for people behind (anisotropy)
        if self.n > 1:
            dx = px[:, None] - px[None, :]
            dy = py[:, None] - py[None, :]
            d = np.sqrt(dx * dx + dy * dy)
            np.fill_diagonal(d, np.inf)
            inv = 1.0 / np.maximum(d, 1e-9)
            cos = -(ex[:, None] * dx + ey[:, None] * dy) * inv
            mag = _A_AGENT * np.exp((2 * r - d) / _B_AGENT)
            mag *= (_LAMBDA + (1.0 - _LAMBDA) * 0.5 * (1.0 + cos)) * inv
            fx += (mag * dx).sum(axis=1)
            fy += (mag * dy).sum(axis=1)
        # robot: repelled by the closest point of the robot's next second of travel
        if self._robot is not None:
            rx, ry = self._robot[0], self._robot[1]
            vx, vy = self._robot_vel * _ROBOT_LOOKAHEAD
            ax, ay = px - rx, py - ry
            rdd = vx * vx + vy * vy
            if rdd > 1e-12:
                t = np.minimum(np.maximum((ax * vx + ay * vy) / rdd, 0.0), 1.0)
                ax, ay = ax - t * vx, ay - t * vy
            d = np.sqrt(ax * ax + ay * ay)
            mag = _A_ROBOT * np.exp((r + self._robot_radius - d) / _B_ROBOT) / np.maximum(d, 1e-9)
            fx += mag * ax
            fy += mag * ay
        a, sd, inv_dd, segs = sub
        if len(a):
            if self._wall_cache is None:
                self._wall_cache = _point_seg(pos, a, sd, inv_dd)
            dx, dy, d = self._wall_cache
            mag = np.where(d - r < _WALL_REACH, _A_WALL * np.exp((r - d) / _B_WALL), 0.0)
            mag /= np.maximum(d, 1e-9)
            fx += (mag * dx).sum(axis=1)
            fy += (mag * dy).sum(axis=1)
        vx = vel[:, 0] + h * fx
        vy = vel[:, 1] + h * fy
        cap = np.minimum(1.0, MAX_SPEED / np.maximum(np.sqrt(vx * vx + vy * vy), 1e-12))
        new = np.stack([px + h * vx * cap, py + h * vy * cap], axis=1)
        # hard constraints: people apart, then walls (walls win)
        if self.n > 1:
            for _ in range(2):
                dx = new[:, 0:1] - new[:, 0]
                dy = new[:, 1:2] - new[:, 1]
                d = np.sqrt(dx * dx + dy * dy)
                np.fill_diagonal(d, np.inf)
                over = np.maximum(2 * r - d, 0.0)
                if not over.any():
                    break
                over *= 0.5 / np.maximum(d, 1e-9)
                new = new + np.stack([(over * dx).sum(axis=1), (over * dy).sum(axis=1)], axis=1)
        self._wall_cache = None
        if len(a):
            new = self._project_walls(pos, new, sub)
        # position-based velocity, capped (the stored position keeps the constraints)
        vel = (new - pos) / h
        speed = np.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2)
        vel *= np.minimum(1.0, MAX_SPEED / np.maximum(speed, 1e-12))[:, None]
        self._pos = new
        self._vel = vel
        self._phase = (self._phase + speed * h / self._stride) % 1.0
        # goals reached -> next goal
        gx, gy = self._goal[:, 0] - new[:, 0], self._goal[:, 1] - new[:, 1]
        reached = gx * gx + gy * gy < _GOAL_TOL**2
        if reached.any():
            for i in np.flatnonzero(reached):
                self._goal[i] = self._next_goal(i)

    def _project_walls(self, old: np.ndarray, new: np.ndarray, sub: tuple) -> np.ndarray:
        """Undo moves that cross a segment, then push everyone to >= radius from every segment.

        Leaves the wall offsets of the returned positions in ``self._wall_cache`` when no push
        was needed (the usual case), so the next sub-step's wall forces reuse them.
        """
        a, sd, inv_dd, segs = sub
        r = self.radius
        mv = new - old
        if np.max(mv[:, 0] ** 2 + mv[:, 1] ** 2) > (0.5 * r) ** 2:  # only a long move can tunnel
            crossed = (_seg_seg_dist(old, new, segs) <= 0.0).any(axis=1)
            if crossed.any():
                new = np.where(crossed[:, None], old, new)
        rows = np.arange(len(new))
        for _ in range(4):
            cache = _point_seg(new, a, sd, inv_dd)
            dx, dy, d = cache
            j = np.argmin(d, axis=1)
            dmin = d[rows, j]
            bad = dmin < r
            if not bad.any():
                self._wall_cache = cache
                break
            inv = 1.0 / np.maximum(dmin, 1e-12)
            nrm = np.stack([dx[rows, j] * inv, dy[rows, j] * inv], axis=1)
            zero = dmin < 1e-9  # centre exactly on the segment: use the side it came from
            if zero.any():
                seg_d = sd[j[zero]]
                perp = np.stack([-seg_d[:, 1], seg_d[:, 0]], axis=1)
                perp /= np.maximum(np.hypot(perp[:, 0], perp[:, 1]), 1e-12)[:, None]
                side = np.sign(np.einsum("ij,ij->i", old[zero] - a[j[zero]], perp))
                nrm[zero] = perp * np.where(side == 0, 1.0, side)[:, None]
            push = np.where(bad, r + 1e-4 - dmin, 0.0)
            new = new + push[:, None] * nrm
        return new

    # ----------------------------------------------------------------------------- geometry
    def _clearance(self, pts: np.ndarray) -> np.ndarray:
        """(K,) distance from each point (K, 2) to the nearest segment."""
        if len(self._segs) == 0:
            return np.full(len(pts), np.inf)
        return _point_seg(pts, self._a, self._d, self._inv_dd)[2].min(axis=1)

    def _path_clear(self, p0: np.ndarray, p1: np.ndarray, clearance: float) -> np.ndarray:
        """(K,) bool: straight paths p0 -> p1 keep at least ``clearance`` from every segment."""
        p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
        p0 = np.broadcast_to(np.asarray(p0, dtype=np.float64), p1.shape)
        if len(self._segs) == 0 or len(p1) == 0:
            return np.ones(len(p1), dtype=bool)
        # only the (path, segment) pairs whose bounding boxes come within `clearance`
        lo = np.minimum(p0, p1) - clearance
        hi = np.maximum(p0, p1) + clearance
        k, n = np.nonzero(np.all((self._seg_hi[None] >= lo[:, None])
                                 & (self._seg_lo[None] <= hi[:, None]), axis=2))
        nearest = np.full(len(p1), np.inf)
        np.minimum.at(nearest, k, _pair_dist(p0[k], p1[k], self._segs[n, 0], self._segs[n, 1]))
        return nearest >= clearance

    def _apart(self, pts: np.ndarray, i: int) -> np.ndarray:
        """(K,) bool: points keep people apart from agents < i and off the robot."""
        ok = np.ones(len(pts), dtype=bool)
        if i > 0:
            d = np.hypot(*(pts[:, None, :] - self._pos[None, :i, :]).transpose(2, 0, 1))
            ok &= d.min(axis=1) >= 2 * self.radius + 0.1
        if self._robot is not None:
            d = np.hypot(*(pts - self._robot[:2]).T)
            ok &= d >= self.radius + self._robot_radius + 0.5
        return ok

    def _robot_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y, yaw = self._robot
        return np.array([x, y]), np.array([math.cos(yaw), math.sin(yaw)]), np.array(
            [-math.sin(yaw), math.cos(yaw)]
        )

    # ----------------------------------------------------------------------------- placement
    def _spawn(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Start position and first goal of agent ``i`` (falls back to wandering)."""
        kind = self.kinds[i]
        rng, k = self._rng, _N_CANDIDATES
        if kind != "wander" and self._robot is not None:
            o, f, left = self._robot_frame()
            if kind == "crossing":
                d = rng.uniform(1.5, 5.0, k)
                side = rng.choice([-1.0, 1.0], k)
                start = o + d[:, None] * f + (side * rng.uniform(1.0, 3.0, k))[:, None] * left
                goal = o + d[:, None] * f - (side * rng.uniform(1.0, 3.0, k))[:, None] * left
            elif kind == "towards":
                start = (o + rng.uniform(3.0, 6.0, k)[:, None] * f
                         + rng.uniform(-0.5, 0.5, k)[:, None] * left)
                goal = (o - rng.uniform(1.5, 3.0, k)[:, None] * f
                        + rng.uniform(-0.5, 0.5, k)[:, None] * left)
            else:  # away
                start = (o + rng.uniform(1.5, 4.0, k)[:, None] * f
                         + rng.uniform(-1.0, 1.0, k)[:, None] * left)
                goal = start + rng.uniform(3.0, 8.0, k)[:, None] * f
            ok = (self._clearance(start) >= self.radius + 0.05) & self._apart(start, i)
            ok &= self._path_clear(o, start, 0.05)  # same region as the robot
            ok &= self._path_clear(start, goal, 0.9 * self.radius)
            ok &= self._clearance(goal) >= self.radius + 0.05
            if ok.any():
                j = int(np.argmax(ok))
                return start[j], goal[j]
            # start feasible but goal blocked: keep the start, walk as far as visible
            ok_start = (self._clearance(start) >= self.radius + 0.05) & self._apart(start, i)
            ok_start &= self._path_clear(o, start, 0.05)
            if ok_start.any():
                j = int(np.argmax(ok_start))
                g = self._visible_along(start[j], goal[j] - start[j])
                return start[j], (g if g is not None else self._wander_goal(start[j]))
        # wander (or fallback): a free point apart from the others and off the robot
        p = None
        for _ in range(_N_CANDIDATES * 2):
            p = np.asarray(self._sample_free(rng, self.radius + 0.1), dtype=np.float64)[:2]
            if self._apart(p[None], i)[0] and self._clearance(p[None])[0] >= self.radius + 0.02:
                break
        return p, self._wander_goal(p)

    def _visible_along(self, p: np.ndarray, direction: np.ndarray, min_len: float = 1.0):
        """Farthest point along ``direction`` (up to its length) visible with clearance, or None."""
        length = float(np.hypot(*direction))
        if length < min_len:
            return None
        u = direction / length
        lens = np.linspace(min_len, length, 12)
        ends = p + lens[:, None] * u
        ok = self._path_clear(p, ends, 0.9 * self.radius) & (
            self._clearance(ends) >= self.radius + 0.05
        )
        if not ok[0]:
            return None
        last = int(np.argmin(ok)) - 1 if not ok.all() else len(ok) - 1
        return ends[last]

    def _wander_goal(self, p: np.ndarray) -> np.ndarray:
        """A random goal in line of sight (with clearance) from ``p``, at least 1 m away."""
        rng = self._rng
        for batch in (3, _N_CANDIDATES - 3):  # candidates drawn lazily, in two batches
            cand = np.array(
                [np.asarray(self._sample_free(rng, self.radius + 0.1), dtype=np.float64)[:2]
                 for _ in range(batch)]
            )
            ok = self._path_clear(p, cand, 0.9 * self.radius) & (np.hypot(*(cand - p).T) >= 1.0)
            if ok.any():
                return cand[int(np.argmax(ok))]
        # nothing visible: the farthest free point along one of 12 directions
        th = rng.uniform(0.0, 2 * np.pi) + np.arange(12) * (2 * np.pi / 12)
        u = np.stack([np.cos(th), np.sin(th)], axis=1)
        lens = np.array([0.5, 1.0, 2.0, 3.0, 5.0])
        ends = p[None, None, :] + lens[None, :, None] * u[:, None, :]  # (12, 5, 2)
        ok = self._path_clear(p, ends.reshape(-1, 2), 0.9 * self.radius).reshape(12, 5)
        reach = np.where(ok.all(axis=1), 5, np.argmin(ok, axis=1))  # number of clear lengths
        best = int(np.argmax(reach))
        if reach[best] == 0:
            return p.copy()  # boxed in: stand; the stuck timer retries later
        return ends[best, reach[best] - 1] * 1.0

    def _next_goal(self, i: int) -> np.ndarray:
        """Next goal of agent ``i`` after reaching one (its scenario, else wander)."""
        p = self._pos[i]
        kind = self.kinds[i]
        self._detour[i] = False  # a detour ends at its goal; the scenario resumes
        if kind == "wander" or self._robot is None:
            return self._wander_goal(p)
        rng, k = self._rng, _N_CANDIDATES
        o, f, left = self._robot_frame()
        fwd, lat = float((p - o) @ f), float((p - o) @ left)
        if kind == "crossing":
            side = 1.0 if lat >= 0 else -1.0  # cross to the other side
            d = np.concatenate([[np.clip(fwd, 1.5, 5.0)], rng.uniform(1.5, 5.0, k - 1)])
            goal = o + d[:, None] * f - (side * rng.uniform(1.0, 3.0, k))[:, None] * left
        elif kind == "towards":
            if fwd > 1.0:  # ahead: walk towards and past the robot
                goal = (o - rng.uniform(1.5, 3.0, k)[:, None] * f
                        + rng.uniform(-0.5, 0.5, k)[:, None] * left)
            else:  # behind or beside: get ahead again
                goal = (o + rng.uniform(3.0, 6.0, k)[:, None] * f
                        + rng.uniform(-1.0, 1.0, k)[:, None] * left)
        else:  # away
            ahead = max(fwd, 1.5) + rng.uniform(3.0, 8.0, k)
            goal = o + ahead[:, None] * f + np.clip(lat, -1.0, 1.0) * left
        ok = self._path_clear(p, goal, 0.9 * self.radius)
        ok &= (self._clearance(goal) >= self.radius + 0.05) & (np.hypot(*(goal - p).T) >= 1.0)
        if ok.any():
            return goal[int(np.argmax(ok))]
        g = self._visible_along(p, goal[0] - p)
        return g if g is not None else self._wander_goal(p)

    # ----------------------------------------------------------------------------- helpers
    @staticmethod
    def _check_pose(pose: Sequence[float] | None) -> np.ndarray | None:
        if pose is None:
            return None
        arr = np.asarray(pose, dtype=np.float64).reshape(-1)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"robot_pose must be finite (x, y, yaw), got {pose!r}")
        return arr

    @staticmethod
    def _ro(arr: np.ndarray) -> np.ndarray:
        v = arr.view()
        v.flags.writeable = False
        return v
