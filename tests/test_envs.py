"""Every registered vunet_gym environment, Minigrid style: checkers, render, pickling, seeding."""

import pickle

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.envs.registration import ENV_IDS

FAST = {"buildings": [3]}


@pytest.fixture(params=ENV_IDS)
def env_id(request):
    return request.param


def make(env_id, **kw):
    return gym.make(env_id, **(FAST | kw))


def test_gymnasium_and_sb3_checkers(env_id):
    env = make(env_id)
    try:
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    finally:
        env.close()


def test_render_rgb_array(env_id):
    env = make(env_id, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        assert frame.shape[0] == env.unwrapped.config["map_height"]
        assert frame.shape[1] > frame.shape[0]  # map beside the fisheye view
        assert frame.std() > 10
    finally:
        env.close()


def test_pickle_round_trip_gives_a_working_env(env_id):
    env = make(env_id)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    try:
        assert clone.config == env.unwrapped.config
        obs, _ = clone.reset(seed=1)
        assert clone.observation_space.contains(obs)
    finally:
        env.close()
        clone.close()


def _rollout(env_id, seed, steps):
    env = make(env_id, buildings=None)
    rng = np.random.default_rng(123)
    try:
        obs, info = env.reset(seed=seed)
        out = [(obs, info["pose"])]
        for _ in range(steps):
            obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            out.append((obs, info["pose"], reward))
            if term or trunc:
                obs, info = env.reset()
        return out, info["building"]
    finally:
        env.close()


def test_same_seed_same_episode(env_id):
    steps = 50 if env_id.endswith("Crossing-v0") else 15
    a, building_a = _rollout(env_id, 5, steps)
    b, building_b = _rollout(env_id, 5, steps)
    assert building_a == building_b
    for sa, sb in zip(a, b, strict=True):
        for key in sa[0]:
            np.testing.assert_array_equal(sa[0][key], sb[0][key])
        np.testing.assert_array_equal(sa[1], sb[1])


def test_different_seed_different_building(env_id):
    buildings = set()
    for seed in (1, 2, 3):
        env = make(env_id, buildings=None)
        buildings.add(env.reset(seed=seed)[1]["building"])
        env.close()
    assert len(buildings) == 3


def test_subproc_vec_env_two_processes(env_id):
    venv = SubprocVecEnv([lambda: make(env_id) for _ in range(2)], start_method="fork")
    try:
        venv.seed(0)
        obs = venv.reset()
        assert obs["image"].shape == (2, 128, 128, 3)
        obs, rewards, dones, infos = venv.step(np.zeros((2, 2), np.float32))
        assert rewards.shape == (2,) and len(infos) == 2
    finally:
        venv.close()


def test_bad_actions():
    env = make("vunet_gym/Static-v0")
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(np.array([np.nan, 0.0], np.float32))
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(np.array([0.1, np.inf], np.float32))
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(3, np.float32))
        _, _, _, _, info = env.step(np.array([5.0, -3.0], np.float32))
        np.testing.assert_allclose(info["twist_cmd"], [0.5, -1.0])
    finally:
        env.close()


def test_unknown_config_key_lists_valid_keys():
    with pytest.raises(ValueError, match="unknown config keys.*n_people"):
        gym.make("vunet_gym/Static-v0", n_peeple=3)


def test_image_view_none_renders_no_camera_and_keeps_the_depth():
    """A policy that sees only depth and the goal: no image entries, same depth and poses as
    the env with the camera (the depth noise does not depend on the colour render)."""
    runs = []
    for view in ("fisheye", None):
        env = make("vunet_gym/Static-v0", image_view=view, depth=True)
        try:
            obs, _ = env.reset(seed=4)
            obs, _, _, _, info = env.step(np.array([0.3, 0.2], np.float32))
            assert env.observation_space.contains(obs)
            runs.append((obs, info["pose"]))
        finally:
            env.close()
    (with_camera, pose_a), (without, pose_b) = runs
    assert set(with_camera) - set(without) == {"image", "prev_image"}
    np.testing.assert_array_equal(with_camera["depth"], without["depth"])
    np.testing.assert_array_equal(pose_a, pose_b)
    with pytest.raises(ValueError, match="image_view must be one of .* or None"):
        gym.make("vunet_gym/Static-v0", image_view="panorama")


def test_close_frees_the_client():
    env = make("vunet_gym/Static-v0")
    env.reset(seed=0)
    client = env.unwrapped.client
    env.close()
    assert not p.isConnected(client)


def test_measured_twist_tracks_the_command():
    env = make("vunet_gym/Static-v0", buildings=[0])
    try:
        env.reset(seed=0)
        plan = env.unwrapped.plan
        centre = np.unravel_index(np.argmax(plan.clearance), plan.clearance.shape)
        xy = np.array(centre[::-1]) * 0.05
        for cmd in ([0.3, 0.0], [0.2, 0.6], [0.0, -1.0], [-0.2, 0.0]):
            env.unwrapped.place_robot(xy[0], xy[1], 0.0)
            for _ in range(2):
                obs, _, term, _, info = env.step(np.array(cmd, np.float32))
            assert not term
            np.testing.assert_allclose(obs["twist"], cmd, atol=0.03)
            np.testing.assert_allclose(info["odom_twist"], cmd, atol=0.03)
    finally:
        env.close()


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_simulate_looks_ahead_and_leaves_the_world_untouched(physics):
    env = make("vunet_gym/Pedestrians-v0", physics=physics).unwrapped
    twin = make("vunet_gym/Pedestrians-v0", physics=physics).unwrapped
    try:
        env.reset(seed=4)
        twin.reset(seed=4)
        action = np.array([0.3, 0.2], np.float32)
        future = env.simulate(np.tile(action, (3, 1)))
        assert 1 <= len(future) <= 3
        assert not np.allclose(future[0]["pose"], env._pose)
        for _ in range(3):
            a = env.step(action)
            b = twin.step(action)
            np.testing.assert_array_equal(a[0]["image"], b[0]["image"])
            np.testing.assert_array_equal(a[4]["people"], b[4]["people"])
        np.testing.assert_allclose(future[-1]["pose"], a[4]["pose"], atol=1e-6)
        # looking ahead before every step (as the oracle shield does) changes nothing, exactly:
        # restoring pybullet's own saved state drifted by centimetres within 40 steps
        rng = np.random.default_rng(0)
        for _ in range(40):
            env.simulate(np.tile([0.5, 1.0], (4, 1)))
            cmd = np.array([rng.uniform(0.0, 0.5), rng.uniform(-1.0, 1.0)], np.float32)
            a, b = env.step(cmd), twin.step(cmd)
            np.testing.assert_array_equal(a[4]["pose"], b[4]["pose"])
            np.testing.assert_array_equal(a[4]["people"], b[4]["people"])
            if a[2]:
                break
    finally:
        env.close()
        twin.close()
