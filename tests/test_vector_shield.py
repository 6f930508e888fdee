"""``VecShield``: one batched FloorNet call per vector step, the per-env shield's decisions, the
fail safe per sub-env, and sub-envs in worker processes."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym import FloorNet
from vunet_gym.models.floornet import FloorNetModel
from vunet_gym.shields.base import PredictionError
from vunet_gym.shields.floor_shield import FloorShield
from vunet_gym.shields.vector import VecShield, VectorShield

pytestmark = pytest.mark.usefixtures("one_torch_thread")

P_MIN = 0.4  # the random net's footprint scores spread over 0.24 .. 0.42: every rule fires


def make_env() -> gym.Env:
    """Static-v0 in building 3, 6-step episodes (module level: workers import it)."""
    return gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=6)


class CountingNet:
    """A FloorNet that counts its calls and batch sizes; items whose current frame is ``bad``
    raise (``fail`` "raise") or come back NaN (``fail`` "nan")."""

    def __init__(self, net: FloorNet, bad: np.ndarray | None = None, fail: str = "") -> None:
        self.net, self.image_size, self.steps = net, net.image_size, net.steps
        self.bad, self.fail, self.batches = bad, fail, []

    def future(self, prev, cur, twist):
        maps = self.net.future(prev, cur, twist)
        self.batches.append(len(maps))
        frames = np.reshape(cur, (-1, *np.shape(cur)[-3:]))  # (N, S, S, 3) or one (S, S, 3)
        hit = [self.bad is not None and np.array_equal(c, self.bad) for c in frames]
        if any(hit) and self.fail == "raise":
            raise PredictionError("bad frame")
        maps[np.array(hit, bool)] = np.nan
        return maps


@pytest.fixture(scope="module")
def net() -> FloorNet:
    """A random-init two-frame FloorNet, its head scaled so that footprint scores spread."""
    torch.manual_seed(0)
    model = FloorNetModel(4, 128, frames=2, steps=5)
    with torch.no_grad():
        model.head.weight.mul_(30.0)
    return FloorNet(model, precision="fp32")


def actions(steps: int, envs: int) -> np.ndarray:
    """(steps, envs, 2) seeded forward-driving commands [v m/s, omega rad/s]."""
    rng = np.random.default_rng(0)
    return np.stack([rng.uniform(0.0, 0.5, (steps, envs)), rng.uniform(-1.0, 1.0, (steps, envs))],
                    axis=-1).astype(np.float32)


def rollout(venv, steps: int = 14) -> list[tuple]:
    """Seeded reset, then ``steps`` steps: per step, per sub-env (executed, source, p, reward,
    done, cost)."""
    venv.seed(0)
    venv.reset()
    out = []
    for a in actions(steps, venv.num_envs):
        _, rewards, dones, infos = venv.step(a)
        out.append([(i["shield"]["executed"], i["shield"]["source"], i["shield"]["probabilities"],
                     float(r), bool(d), i["cost"])
                    for i, r, d in zip(infos, rewards, dones, strict=True)])
    venv.close()
    return out


def test_batched_decisions_are_the_per_env_shields(net):
    """Same seeds, same commands: the batched shield executes the per-env FloorShield's actions
    (through episode ends), with one net call of all 3 sub-envs per step."""
    per_env = rollout(DummyVecEnv([lambda: FloorShield(make_env(), floornet=net, p_min=P_MIN)] * 3))
    counting = CountingNet(net)
    batched = VecShield(DummyVecEnv([make_env] * 3), "floor", floornet=counting, p_min=P_MIN)
    counting.batches.clear()  # the construction's check of the net, per decider
    batched = rollout(batched)
    assert counting.batches == [3] * 14
    sources = set()
    for step_a, step_b in zip(per_env, batched, strict=True):
        for (ex_a, src_a, p_a, *rest_a), (ex_b, src_b, p_b, *rest_b) in zip(step_a, step_b,
                                                                       strict=True):
            np.testing.assert_array_equal(ex_a, ex_b)
            np.testing.assert_allclose(p_a, p_b, atol=1e-5)
            assert src_a == src_b and rest_a == rest_b
            sources.add(src_a)
    assert len(sources) >= 3  # the comparison covers several rules
    assert any(d for step in batched for *_, d, _ in step)  # and episode ends


def gymnasium_rollout(venv, steps: int = 14) -> list[dict]:
    """Seeded reset, then ``steps`` steps of a Gymnasium vector env: per step the rewards and
    the shield infos (arrays over sub-envs, "_" masks; none when every sub-env resets)."""
    venv.reset(seed=0)
    out = []
    for a in actions(steps, venv.num_envs):
        _, rewards, _, _, infos = venv.step(a)
        shield = infos.get("shield", {})
        out.append({"reward": rewards, "mask": infos.get("_shield", np.zeros(len(a), bool)),
                    **{k: shield.get(k, ()) for k in ("executed", "source", "probabilities")}})
    venv.close()
    return out


def test_gymnasium_vector_shield_decides_as_a_shield_per_sub_env(net):
    """Also through next-step autoresets: the resetting sub-env is not assessed."""
    per_env = gymnasium_rollout(gym.vector.SyncVectorEnv(
        [lambda: FloorShield(make_env(), floornet=net, p_min=P_MIN)] * 2))
    counting = CountingNet(net)
    batched = VectorShield(gym.vector.SyncVectorEnv([make_env] * 2), "floor", floornet=counting,
                           p_min=P_MIN)
    counting.batches.clear()  # the construction's check of the net, per decider
    batched = gymnasium_rollout(batched)
    for a, b in zip(per_env, batched, strict=True):
        np.testing.assert_array_equal(a["mask"], b["mask"])
        np.testing.assert_array_equal(np.array(list(a["executed"])),
                                      np.array(list(b["executed"])))
        np.testing.assert_allclose(np.array(list(a["probabilities"]), float),
                                   np.array(list(b["probabilities"]), float), atol=1e-5)
        assert list(a["source"]) == list(b["source"])
        np.testing.assert_array_equal(a["reward"], b["reward"])
    assert len({src for s in batched for src in s["source"]}) >= 3
    assessed = [int(s["mask"].sum()) for s in batched]  # one call per step with any to assess
    assert min(assessed) < 2 and counting.batches == [n for n in assessed if n]


@pytest.mark.parametrize("fail", ["raise", "nan"])
def test_one_sub_envs_bad_frame_stops_that_sub_env_only(net, fail):
    probe = make_env()
    bad = probe.reset(seed=0)[0]["image"]  # sub-env 0's first frame under seed 0
    probe.close()
    shield = VecShield(DummyVecEnv([make_env] * 2), "floor",
                       floornet=CountingNet(net, bad, fail), p_min=P_MIN)
    shield.net.batches.clear()  # the construction's check of the net, per decider
    shield.seed(0)
    shield.reset()
    infos = shield.step(np.array([[0.3, 0.0], [0.3, 0.0]], np.float32))[3]
    first, second = infos[0]["shield"], infos[1]["shield"]
    assert first["source"] == "stop" and first["failure"]
    assert ("bad frame" in first["failure"]) == (fail == "raise")
    assert not second["failure"] and np.isfinite(second["probabilities"]).all()
    batches = shield.net.batches  # after a failed batch each sub-env calls alone
    assert batches[0] == 2 and set(batches[1:]) == ({1} if fail == "raise" else set())
    shield.close()


def test_subprocess_sub_envs_with_the_model_in_this_process(net):
    counting = CountingNet(net)
    shield = VecShield(SubprocVecEnv([make_env] * 2, start_method="forkserver"), "floor",
                       floornet=counting, p_min=P_MIN)
    counting.batches.clear()  # the construction's check of the net, per decider
    steps = rollout(shield, steps=3)
    assert counting.batches == [2] * 3
    assert all(len(s) == 2 and s[0][1] and s[1][1] for s in steps)


def test_vector_shields_import_from_the_package():
    import vunet_gym.shields as shields

    assert shields.VecShield is VecShield and shields.VectorShield is VectorShield
    default = [line for line in shields.__doc__.splitlines() if "default" in line]
    assert default and all("FloorShield" in line for line in default)  # the default shield


@pytest.mark.parametrize("name", ["depth", "oracle"])
def test_shields_that_read_a_sub_envs_world_are_refused_up_front(name):
    venv = DummyVecEnv([make_env])
    with pytest.raises(ValueError, match=rf"{name!r}: it reads each sub-env's world.*wrap each "
                                         r"sub-env in it.*accepts a registry name \('floor', "
                                         r"'vunet', 'vunet-gonet'\) or a callable"):
        VecShield(venv, name)
    venv.close()
    venv = gym.vector.SyncVectorEnv([make_env], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    with pytest.raises(ValueError, match="next-step autoreset"):
        VectorShield(venv, "floor")
    venv.close()


class Wary(FloorShield):
    """A user's own shield: the floor shield that never lets a proposal faster than 0.3 m/s
    through (its p(t + 1) is 0 then)."""

    def _probabilities(self, obs, twists):
        p = super()._probabilities(obs, twists)
        p[twists[:, 0, 0] > 0.3, 1] = 0.0
        return p


def test_a_users_own_shield_is_batched_as_it_decides_per_env(net):
    per_env = rollout(DummyVecEnv([lambda: Wary(make_env(), floornet=net, p_min=P_MIN)] * 2))
    counting = CountingNet(net)
    batched = VecShield(DummyVecEnv([make_env] * 2), Wary, floornet=counting, p_min=P_MIN)
    counting.batches.clear()  # the construction's check of the net, per decider
    batched = rollout(batched)
    assert counting.batches == [2] * 14  # one batched FloorNet call per step
    for step_a, step_b in zip(per_env, batched, strict=True):
        for (ex_a, src_a, *_), (ex_b, src_b, *_) in zip(step_a, step_b, strict=True):
            np.testing.assert_array_equal(ex_a, ex_b)
            assert src_a == src_b
    assert all(ex[0] <= 0.3 for step in batched for ex, *_ in step)
    with pytest.raises(TypeError, match="shield must be one of .* or a callable"):
        VecShield(DummyVecEnv([make_env]), 3)
    with pytest.raises(TypeError, match="returned a str, not a Shield"):
        VecShield(DummyVecEnv([make_env]), lambda env, **kw: "floor")


def test_sub_envs_of_another_control_period_are_refused(net):
    venv = DummyVecEnv([lambda: gym.make("vunet_gym/Static-v0", buildings=[3], control_hz=10)])
    with pytest.raises(ValueError, match="control period of 1/3 s"):
        VecShield(venv, "floor", floornet=net)
    venv.close()


def test_bench_rl_keys_on_a_tiny_run(net):
    from vunet_gym.bench.rl import bench_rl, format_bench_rl

    result = json.loads(json.dumps(bench_rl(envs=2, steps=3, floornet=net)))
    for key in ("envs", "unshielded_steps_per_s", "shielded_steps_per_s", "batched_steps_per_s",
                "camera_free_steps_per_s", "batched_vs_camera_free", "cpu", "isa", "threads"):
        assert key in result
    assert result["envs"] == 2 and result["batched_steps_per_s"] > 0
    assert result["batched_vs_camera_free"] == pytest.approx(
        result["batched_steps_per_s"] / result["camera_free_steps_per_s"])
    assert "batched shield" in format_bench_rl(result)
