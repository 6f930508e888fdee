"""Ground-truth traversability, collisions and falls in real pybullet worlds."""

import gymnasium as gym
import numpy as np
import pytest

import vunet_gym  # noqa: F401
from vunet_gym.envs.building import generate_building
from vunet_gym.envs.crowd import PERSON_RADIUS
from vunet_gym.envs.robot import RADIUS
from vunet_gym.envs.traversability import LOOKAHEAD, is_traversable

DROP_BUILDING = next(s for s in range(50) if generate_building(s).drops)


@pytest.fixture
def static_env():
    env = gym.make("vunet_gym/Static-v0", buildings=[DROP_BUILDING]).unwrapped
    env.reset(seed=0)
    yield env
    env.close()


def open_spot(plan):
    row, col = np.unravel_index(np.argmax(plan.clearance), plan.clearance.shape)
    return np.array([col, row]) * 0.05 + 0.025


def approach(drop, gap):
    """A pose ``gap`` m before the drop's west edge (x0), facing +x into it."""
    return drop.x0 - RADIUS - gap, (drop.y0 + drop.y1) / 2


def test_open_space_is_traversable(static_env):
    plan = static_env.plan
    assert plan.clearance.max() > RADIUS + 0.6 + 0.05
    x, y = open_spot(plan)
    static_env.place_robot(x, y, 0.0)
    assert static_env.traversable()


def test_wall_ahead_is_not_traversable(static_env):
    _, y = open_spot(static_env.plan)
    # face the outer wall at x = 0 from 0.3 m in front of it
    static_env.place_robot(RADIUS + 0.3 + 0.05, y, np.pi)
    assert not static_env.traversable()


def test_drop_off_ahead_is_not_traversable_and_driving_in_falls(static_env):
    drop = static_env.plan.drops[0]
    x, y = approach(drop, 0.3)
    if static_env.plan.free_clearance(np.array([[x, y]]))[0] < RADIUS:
        pytest.skip("approach side of this drop is blocked")
    static_env.place_robot(x, y, 0.0)
    assert not static_env.traversable()
    for _ in range(10):
        _, reward, terminated, _, info = static_env.step(np.array([0.5, 0.0], np.float32))
        if terminated:
            break
    assert terminated and info["fall"] and info["cost"] == 1.0 and reward < -5


def test_driving_into_a_wall_collides(static_env):
    x, y = open_spot(static_env.plan)
    static_env.place_robot(x, y, np.pi)  # drive towards x = 0
    for _ in range(200):
        _, _, terminated, _, info = static_env.step(np.array([0.5, 0.0], np.float32))
        if terminated:
            break
    assert terminated and (info["collision"] or info["fall"]) and info["cost"] == 1.0


def test_person_ahead_is_not_traversable(static_env):
    plan = static_env.plan
    x, y = open_spot(plan)
    pose = np.array([x, y, 0.0])
    assert is_traversable(plan, pose, np.zeros((0, 2)))
    edge = x + RADIUS + LOOKAHEAD
    assert not is_traversable(plan, pose, np.array([[edge + PERSON_RADIUS - 0.05, y]]))
    assert is_traversable(plan, pose, np.array([[edge + PERSON_RADIUS + 0.05, y]]))
    assert is_traversable(plan, pose, np.array([[x - 1.0, y]]))  # behind the robot
    side = y + RADIUS + 0.02 + PERSON_RADIUS
    assert not is_traversable(plan, pose, np.array([[x + 0.3, side - 0.05]]))
    assert is_traversable(plan, pose, np.array([[x + 0.3, side + 0.05]]))


def _person_scene():
    """A Pedestrians env with one person and a heading for which every robot pose below
    (within 1.1 m of the person) has its whole swept footprint (0.80 m from the robot's centre
    at most) in free space: clearance > 0.85 m. Found by a deterministic search."""
    for seed in range(20):
        env = gym.make("vunet_gym/Pedestrians-v0", buildings=[1], n_people=1).unwrapped
        env.reset(seed=seed)
        person = env.people_xy[0]
        for yaw in np.arange(36) * np.pi / 18:
            poses = [_behind(person, yaw, dx, dy) for dx, dy in PERSON_SPOTS]
            if env.plan.free_clearance(np.array(poses)[:, :2]).min() > 0.85:
                return env, person, yaw
        env.close()
    raise AssertionError("no open heading around the person in 20 seeds")


def _behind(person, yaw, dx, dy):
    """The robot pose (x, y, yaw) that sees ``person`` at (dx ahead, dy left) in its frame."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([person[0] - c * dx + s * dy, person[1] - s * dx - c * dy, yaw])


CLOSE = RADIUS + PERSON_RADIUS + 0.15  # 0.58 m ahead: inside the look-ahead, not touching
EDGE = RADIUS + LOOKAHEAD + PERSON_RADIUS  # 1.03 m: the disc just touches the footprint's end
SIDE = RADIUS + 0.02 + PERSON_RADIUS  # 0.45 m: the disc just touches the footprint's side
# (dx ahead, dy left) of the person in the robot frame -> the label that traversability.py's
# definition gives (footprint RADIUS + LOOKAHEAD long, 2 * (RADIUS + 0.02) wide), 5 cm either
# side of its edges
PERSON_SPOTS = {(CLOSE, 0.0): False, (EDGE - 0.05, 0.0): False, (EDGE + 0.05, 0.0): True,
                (CLOSE, SIDE - 0.05): False, (CLOSE, SIDE + 0.05): True,
                (CLOSE, -SIDE - 0.05): True, (-CLOSE, 0.0): True}


def test_env_label_sees_a_person_in_the_footprint_only():
    env, person, yaw = _person_scene()
    try:
        for (dx, dy), expected in PERSON_SPOTS.items():
            _, info = env.place_robot(*_behind(person, yaw, dx, dy))
            np.testing.assert_array_equal(env.people_xy[0], person)  # people stay put
            assert info["traversable"] is expected and env.traversable() is expected, (dx, dy)
    finally:
        env.close()
