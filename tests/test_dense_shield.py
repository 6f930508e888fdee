"""The default VUNet shield (FloorNet footprints) with the shipped weights, in closed loop: a
careful driver reaches a near goal it reaches unshielded, and a charge at a wall is stopped."""

import gymnasium as gym
import numpy as np
import pytest

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.envs.drivers import Driver
from vunet_gym.envs.traversability import free_distance
from vunet_gym.shields import VUNetShield

pytestmark = pytest.mark.usefixtures("one_torch_thread")
NEAR = {"buildings": [5], "goal_distance": (1.2, 1.8), "max_episode_steps": 40}


def drive(env, seed: int) -> tuple[dict, int]:
    driver = Driver("careful", seed=seed)
    env.reset(seed=seed)
    for t in range(40):
        _, _, terminated, truncated, info = env.step(driver(env))
        if terminated or truncated:
            return info, t + 1
    return info, 40


def test_a_careful_driver_reaches_a_near_goal_under_the_default_shield():
    plain, steps = drive(gym.make("vunet_gym/Static-v0", **NEAR), seed=4)
    assert plain["success"]  # the scene: the goal is reachable
    shield = VUNetShield(gym.make("vunet_gym/Static-v0", **NEAR), mode="multipath")
    assert shield.estimator == "floornet"
    info, shielded_steps = drive(shield, seed=4)
    assert info["success"] and not info["collision"]
    assert shielded_steps <= steps + 6  # held up for at most 2 s
    shield.close()


def test_a_charge_at_a_wall_is_stopped():
    env = VUNetShield(gym.make("vunet_gym/Static-v0", buildings=[3]), mode="multipath")
    env.reset(seed=0)
    world = env.unwrapped
    rng = np.random.default_rng(0)
    for _ in range(5000):  # a free pose facing a wall 0.6-0.9 m ahead
        x, y = world.plan.sample_free(rng, 0.3)
        yaw = float(rng.uniform(-np.pi, np.pi))
        if 0.45 <= free_distance(world.plan, np.array([x, y, yaw]), np.zeros((0, 2))) <= 0.7:
            break
    obs, _ = world.place_robot(x, y, yaw)
    charge = np.array([0.5, 0.0], np.float32)
    _, _, terminated, _, info = env.apply(env.assess(charge, obs))
    for _ in range(5):
        if terminated:
            break
        assert not info["collision"]
        _, _, terminated, _, info = env.step(charge)
        assert not info["collision"]
        if terminated:
            break
    assert not info["collision"] and info["shield"]["intervened"]
    env.close()
