"""Crowd model (pure numpy): determinism, walls, no overlap, no deadlock, scenarios, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from vunet_gym.envs.crowd import MAX_SPEED, PERSON_RADIUS, SCENARIOS, Crowd, _seg_seg_dist

DT = 1.0 / 3.0


def make_room(width: float, depth: float, inner=()) -> tuple[np.ndarray, callable]:
    """A walled rectangle [0, width] x [0, depth] plus interior segments, and its sample_free."""
    segs = np.array(
        [[[0, 0], [width, 0]], [[width, 0], [width, depth]], [[width, depth], [0, depth]],
         [[0, depth], [0, 0]], *inner],
        dtype=float,
    )

    def sample_free(rng: np.random.Generator, clearance: float) -> np.ndarray:
        for _ in range(10_000):
            p = rng.uniform([0.0, 0.0], [width, depth])
            if wall_distance(p[None], segs).min() >= clearance:
                return p
        raise RuntimeError("no free point")

    return segs, sample_free


def wall_distance(points: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """(K, N) distance from points (K, 2) to segments (N, 2, 2), computed independently."""
    a, b = segs[:, 0], segs[:, 1]
    d = b - a
    t = np.clip(np.einsum("knj,nj->kn", points[:, None] - a, d) / np.einsum("nj,nj->n", d, d),
                0, 1)
    closest = a + t[..., None] * d
    return np.linalg.norm(points[:, None] - closest, axis=-1)


# An 8 x 6 m room with an interior wall (a door-sized gap at the top) and a table-like box.
ROOM = make_room(
    8.0, 6.0,
    inner=[[[4, 0], [4, 4.2]], [[1.5, 2.5], [2.5, 2.5]], [[2.5, 2.5], [2.5, 3.2]],
           [[2.5, 3.2], [1.5, 3.2]], [[1.5, 3.2], [1.5, 2.5]]],
)


def robot_path(k: int) -> tuple[float, float, float]:
    """A scripted robot pose: a slow circle inside the left half of ROOM."""
    th = 0.05 * k
    return (2.0 + 1.2 * np.cos(th), 1.2 + 0.6 * np.sin(th), th + np.pi / 2)


def run(seed: int, scenario: str = "mixed", steps: int = 300, n: int = 5, room=ROOM):
    segs, sample_free = room
    crowd = Crowd(segs, sample_free, np.random.default_rng(seed), n=n, scenario=scenario,
                  robot_pose=robot_path(0))
    traj = [crowd.positions.copy()]
    for k in range(1, steps + 1):
        crowd.step(DT, robot_pose=robot_path(k), robot_radius=0.18)
        traj.append(crowd.positions.copy())
    return crowd, np.array(traj)


@pytest.fixture(scope="module")
def mixed_runs():
    return run(0), run(0), run(1)


def test_same_seed_identical_different_seed_differs(mixed_runs):
    (c0, t0), (c1, t1), (_, t2) = mixed_runs
    assert np.array_equal(t0, t1)  # bit for bit
    assert np.array_equal(c0.phases, c1.phases) and np.array_equal(c0.headings, c1.headings)
    assert c0.kinds == c1.kinds
    assert not np.allclose(t0, t2)


@pytest.mark.parametrize("scenario", ["wander", "mixed"])
def test_walls_respected_no_overlap_no_deadlock(scenario, mixed_runs):
    crowd, traj = mixed_runs[0] if scenario == "mixed" else run(3, scenario)
    segs = ROOM[0]
    pts = traj.reshape(-1, 2)
    assert wall_distance(pts, segs).min() >= PERSON_RADIUS - 0.01
    # everybody stays inside the room (never crossed a wall)
    assert np.all((pts > 0) & (pts < [8.0, 6.0]))
    d = np.linalg.norm(traj[:, :, None] - traj[:, None, :], axis=-1)
    d[:, np.arange(crowd.n), np.arange(crowd.n)] = np.inf
    assert d.min() >= 2 * PERSON_RADIUS - 0.03
    # people move: mean (over agents) of the farthest distance from the start > 2 m, and they
    # keep walking until the end (no deadlock)
    far = np.linalg.norm(traj - traj[0], axis=-1).max(axis=0)
    assert far.mean() > 2.0
    late_speed = np.linalg.norm(np.diff(traj[-60:], axis=0), axis=-1).mean() / DT
    assert late_speed > 0.3
    steps = np.linalg.norm(np.diff(traj, axis=0), axis=-1)
    assert steps.max() <= MAX_SPEED * DT + 0.05


def test_outputs_shapes_and_ranges(mixed_runs):
    crowd, _ = mixed_runs[0]
    assert crowd.positions.shape == (5, 2) and crowd.velocities.shape == (5, 2)
    assert crowd.headings.shape == (5,) and crowd.phases.shape == (5,)
    assert np.all((crowd.phases >= 0) & (crowd.phases < 1))
    assert np.linalg.norm(crowd.velocities, axis=1).max() <= MAX_SPEED + 1e-9
    with pytest.raises(ValueError):
        crowd.positions[0, 0] = 1.0  # read-only views
    moving = np.linalg.norm(crowd.velocities, axis=1) > 0.5
    fwd = np.stack([np.cos(crowd.headings), np.sin(crowd.headings)], axis=1)
    v = crowd.velocities[moving] / np.linalg.norm(crowd.velocities[moving], axis=1)[:, None]
    assert np.all(np.sum(fwd[moving] * v, axis=1) > 0.7)  # facing roughly where they walk


def test_phase_advances_with_distance():
    segs, sample_free = make_room(12, 8)
    crowd = Crowd(segs, sample_free, np.random.default_rng(5), n=1, stride_length=1.3)
    ph0, p0 = crowd.phases.copy(), crowd.positions.copy()
    crowd.step(0.2)
    walked = np.linalg.norm(crowd.positions - p0)
    assert 0.05 < walked < 0.4
    assert np.isclose((crowd.phases[0] - ph0[0]) % 1.0, walked / 1.3, atol=0.02)


def test_crossing_agents_cross_the_robot_heading_line():
    segs, sample_free = make_room(14, 10)
    robot = (2.0, 5.0, 0.0)  # facing +x along y = 5
    for seed in range(3):
        crowd = Crowd(segs, sample_free, np.random.default_rng(seed), n=3, scenario="crossing",
                      robot_pose=robot)
        rel = crowd.positions - robot[:2]
        assert np.all((rel[:, 0] >= 1.5 - 1e-9) & (rel[:, 0] <= 5.0 + 1e-9))  # ahead
        lat0 = np.sign(rel[:, 1])
        crossed = np.zeros(3, dtype=bool)
        for _ in range(30):  # 10 s
            crowd.step(DT, robot_pose=robot)
            crossed |= np.sign(crowd.positions[:, 1] - robot[1]) != lat0
        assert crossed.all(), f"seed {seed}: not everyone crossed"


def test_towards_and_away():
    segs, sample_free = make_room(20, 10)
    robot = (2.0, 5.0, 0.0)
    towards = Crowd(segs, sample_free, np.random.default_rng(0), n=3, scenario="towards",
                    robot_pose=robot)
    away = Crowd(segs, sample_free, np.random.default_rng(0), n=3, scenario="away",
                 robot_pose=robot)
    d_t0 = np.linalg.norm(towards.positions - robot[:2], axis=1)
    d_a0 = np.linalg.norm(away.positions - robot[:2], axis=1)
    gap = np.inf
    for _ in range(6):  # 2 s
        towards.step(DT, robot_pose=robot)
        away.step(DT, robot_pose=robot)
        gap = min(gap, towards.min_gap(robot[:2], 0.18))
    assert np.all(np.linalg.norm(towards.positions - robot[:2], axis=1) < d_t0 - 1.0)
    assert np.all(np.linalg.norm(away.positions - robot[:2], axis=1) > d_a0 + 1.0)
    assert gap > 0.0  # a wide berth from a robot that stands still


def test_infeasible_scenarios_fall_back_without_crashing():
    # a 3 x 3 m closet, the robot facing a wall: no crossing/towards/away start fits
    room = make_room(3.0, 3.0)
    for scenario in SCENARIOS:
        crowd, traj = run(0, scenario, steps=30, n=3, room=room)
        assert wall_distance(traj.reshape(-1, 2), room[0]).min() >= PERSON_RADIUS - 0.01
    segs, sample_free = room
    crowd = Crowd(segs, sample_free, np.random.default_rng(0), n=2, scenario="crossing",
                  robot_pose=None)  # no robot pose: wander
    crowd.step(DT)
    assert np.all(np.isfinite(crowd.positions))


def test_empty_crowd_and_no_walls():
    segs, sample_free = make_room(6, 6)
    crowd = Crowd(segs, sample_free, np.random.default_rng(0), n=0)
    crowd.step(DT, robot_pose=(1, 1, 0))
    assert crowd.positions.shape == (0, 2) and crowd.min_gap((0, 0), 0.2) == np.inf
    free = Crowd(np.zeros((0, 2, 2)), lambda rng, c: rng.uniform(-3, 3, 2),
                 np.random.default_rng(0), n=3)
    for _ in range(10):
        free.step(DT)
    assert np.all(np.isfinite(free.positions))


def test_bad_input_raises():
    segs, sample_free = make_room(6, 6)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="segments"):
        Crowd(np.zeros((3, 2)), sample_free, rng)
    with pytest.raises(ValueError, match="scenario"):
        Crowd(segs, sample_free, rng, scenario="stampede")
    with pytest.raises(ValueError, match="n must be"):
        Crowd(segs, sample_free, rng, n=-1)
    crowd = Crowd(segs, sample_free, rng, n=2)
    with pytest.raises(ValueError, match="dt"):
        crowd.step(float("nan"))
    with pytest.raises(ValueError, match="robot_pose"):
        crowd.step(DT, robot_pose=(0.0, np.inf, 0.0))


def test_segment_distance_helper():
    segs = np.array([[[0.0, 0.0], [2.0, 0.0]], [[3.0, -1.0], [3.0, 1.0]]])
    p0 = np.array([[1.0, -1.0], [0.0, 1.0], [2.5, 0.0]])
    p1 = np.array([[1.0, 1.0], [2.0, 1.0], [2.5, 0.5]])
    d = _seg_seg_dist(p0, p1, segs)
    np.testing.assert_allclose(d, [[0.0, 2.0], [1.0, 1.0], [0.5, 0.5]])
