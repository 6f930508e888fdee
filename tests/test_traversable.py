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


def test_env_label_counts_people():
    env = gym.make("vunet_gym/Pedestrians-v0", buildings=[DROP_BUILDING], n_people=3).unwrapped
    try:
        env.reset(seed=0)
        labels = []
        for _ in range(30):
            _, _, term, _, info = env.step(np.zeros(2, np.float32))
            expected = is_traversable(env.plan, info["pose"], info["people"])
            labels.append(info["traversable"] == expected)
        assert all(labels)
    finally:
        env.close()
