"""Lazy multi-path decisions (``Shield.lazy_paths``) equal the eager ones on real frames: a
reckless driver under the shield in a real pybullet scene, the shipped VUNet, GONet and
FloorNet (untrained nets score every row alike: nothing to decide), a 2-period horizon (half
the rollout), and p_min picked per frame from its own scores so that proposals are kept,
slowed, steered and stopped, and rows refused on p(t) alone."""

import gymnasium as gym
import numpy as np
import pytest

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym import FloorNet, GONet, VUNet
from vunet_gym.envs.drivers import make_driver
from vunet_gym.shields import VUNetShield

DECISIONS = 10
KEYS = ("executed", "source", "alarm", "stop", "failure")


@pytest.fixture(scope="module")
def nets(one_torch_thread):
    return {"vunet": VUNet.from_pretrained(precision="fp32"),
            "gonet": GONet.from_pretrained(precision="fp32"),
            "floornet": FloorNet.from_pretrained(precision="fp32")}


class Remembering:
    """A VUNet that remembers its last rollout (frames or moved maps), so that a second eager
    decision on one frame (at another p_min) costs no rollout."""

    def __init__(self, vunet: VUNet) -> None:
        self.vunet, self.image_size, self.last = vunet, vunet.image_size, None

    def predict(self, *args):
        return self._remembered("predict", args)

    def move_maps(self, *args):
        return self._remembered("move_maps", args)

    def _remembered(self, method: str, args: tuple) -> np.ndarray:
        key = method.encode() + b"".join(np.ascontiguousarray(a).tobytes() for a in args)
        if self.last is None or self.last[0] != key:
            self.last = key, getattr(self.vunet, method)(*args)
        return self.last[1]


def thresholds(p: np.ndarray, slowed: int) -> list[float]:
    """p_min values at which a multi-path decision on scores ``p`` (rows, H + 1) keeps the
    proposal, slows it, steers along a path, and refuses some rows on p(t) alone, where the
    scores allow each."""
    stop, whole, now = p[:, :2].min(axis=1), p.min(axis=1), p[:, 0]
    mine, slow, paths = stop[0], stop[1:1 + slowed].max(), whole[1 + slowed:].max()
    out = [mine - 1e-3]
    if slow > mine:
        out.append((mine + slow) / 2)
    if paths > max(mine, slow):
        out.append((max(mine, slow) + paths) / 2)
    if now.max() > now.min():
        out.append((now.min() + now.max()) / 2)
    return out


def assess_both(shield, action, i):
    """(eager, lazy) verdicts on the shield's current frame, in one state, at the ``i``-th
    (cyclically) p_min picked from the frame's eager scores (``thresholds``)."""
    shield.lazy_paths = False
    p = shield.assess(action)["probabilities"]
    options = thresholds(p, len(shield.slow_factors))
    shield.p_min = float(np.clip(options[i % len(options)], 0, 1))
    eager = shield.assess(action)
    shield.lazy_paths = True
    return eager, shield.assess(action)


@pytest.mark.parametrize("estimator", ["gonet", "floornet"])
def test_lazy_decisions_equal_eager_on_real_frames(nets, estimator):
    env = gym.make("vunet_gym/Static-v0", buildings=[3])
    shield = VUNetShield(env, vunet=Remembering(nets["vunet"]), horizon=2, hold_steps=2,
                         **{estimator: nets[estimator]})
    driver = make_driver("reckless", seed=0)
    shield.reset(seed=0)
    sources, rolled = [], {"eager": 0, "lazy": 0}
    for i in range(DECISIONS):
        eager, lazy = assess_both(shield, driver(shield), i)
        for key in KEYS:
            np.testing.assert_array_equal(lazy[key], eager[key], err_msg=f"{key}, decision {i}")
        scored = lazy["scored"]
        np.testing.assert_allclose(lazy["probabilities"][scored],
                                   eager["probabilities"][scored], atol=1e-6)
        np.testing.assert_array_equal(lazy["probabilities"][:, 0],  # p(t): every row, exactly
                                      eager["probabilities"][:, 0])
        rolled["eager"] += len(scored)
        rolled["lazy"] += int(scored[:, 1:].all(axis=1).sum())
        sources.append(lazy["source"])
        if shield.apply(lazy)[2]:
            shield.reset()
    shield.close()
    assert "proposed" in sources and len(set(sources)) >= 3  # kept, and overruled two ways
    assert rolled["lazy"] < rolled["eager"]


def test_lazy_early_warning_equals_eager_and_skips_the_creep_rollout(nets):
    """Early warning on VUNet + FloorNet (p(t) differs by row): the lazy decision is the eager
    one, with p_min between the riskiest future's p(t) and the creep row's where they differ,
    so that holds are released, crept out of, or kept; the creep row is never rolled out."""
    env = gym.make("vunet_gym/Static-v0", buildings=[3])
    shield = VUNetShield(env, mode="early_warning", vunet=Remembering(nets["vunet"]), horizon=2,
                         hold_steps=2, floornet=nets["floornet"])
    assert shield.candidates(np.array([0.5, 0.0]))[0] == ("riskiest", "creep")
    driver = make_driver("reckless", seed=0)
    shield.reset(seed=0)
    sources = []
    for i in range(DECISIONS):
        action = driver(shield)
        shield.lazy_paths = False
        now = shield.assess(action)["probabilities"][:, 0]
        shield.p_min = float(now.mean()) if i % 2 and now[0] != now[1] else float(now.min())
        eager = shield.assess(action)
        shield.lazy_paths = True
        lazy = shield.assess(action)
        for key in KEYS:
            np.testing.assert_array_equal(lazy[key], eager[key], err_msg=f"{key}, decision {i}")
        np.testing.assert_array_equal(lazy["probabilities"][:, 0], eager["probabilities"][:, 0])
        assert not lazy["scored"][1, 1:].any()  # the creep's p(t) is all it reads
        sources.append(lazy["source"])
        if shield.apply(lazy)[2]:
            shield.reset()
    shield.close()
    assert {"stop", "release", "creep"} <= set(sources)
