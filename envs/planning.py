"""Geodesic distance fields on a building's occupancy grid, for the scripted drivers."""

from __future__ import annotations

import numpy as np

from vunet_gym.envs.building import GRID_RES, BuildingPlan

_NEIGHBOURS = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
               (-1, -1, np.sqrt(2)), (-1, 1, np.sqrt(2)), (1, -1, np.sqrt(2)), (1, 1, np.sqrt(2))]


def _shift(a: np.ndarray, dr: int, dc: int, fill: float) -> np.ndarray:
    out = np.full_like(a, fill)
    h, w = a.shape
    out[max(dr, 0):h + min(dr, 0), max(dc, 0):w + min(dc, 0)] = \
        a[max(-dr, 0):h + min(-dr, 0), max(-dc, 0):w + min(-dc, 0)]
    return out


def geodesic_distance(plan: BuildingPlan, goal: np.ndarray, clearance: float,
                      stride: int = 2) -> np.ndarray:
    """(rows, cols) float32 metres of the shortest 8-connected path to ``goal`` (x, y) through
    cells at least ``clearance`` m from obstacles and drop-offs; inf where unreachable.

    Solved on every ``stride``-th grid cell (vectorised Bellman-Ford sweeps until nothing
    changes) and expanded back to the full grid.
    """
    passable = plan.clearance[::stride, ::stride] >= clearance
    dist = np.full(passable.shape, np.inf, np.float32)
    rows, cols = plan.cells(np.asarray(goal, np.float64).reshape(1, 2))
    r, c = rows[0] // stride, cols[0] // stride
    dist[r, c] = 0.0
    passable[r, c] = True
    res = np.float32(GRID_RES * stride)
    for _ in range(4 * sum(passable.shape)):
        best = dist
        for dr, dc, step in _NEIGHBOURS:
            best = np.minimum(best, _shift(dist, dr, dc, np.inf) + np.float32(step) * res)
        best = np.where(passable, best, np.inf)
        if np.array_equal(best, dist):
            break
        dist = best
    full = np.repeat(np.repeat(dist, stride, axis=0), stride, axis=1)
    return full[:plan.grid.shape[0], :plan.grid.shape[1]]
