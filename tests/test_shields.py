"""The shields: decision rules with stub predictors, fail safe, info contract, checkers, RNG,
vectorised envs and a closed-loop collision the privileged and depth shields prevent."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.shields import (
    DepthShield,
    OracleShield,
    PredictionError,
    VUNetShield,
    riskiest_twist,
)
from vunet_gym.shields import decision as dc
from vunet_gym.shields.decision import multipath_twists, path_names

FAST = {"buildings": [3]}
MARK = 200  # pixel [0, 0, 0] of a stub prediction; the fisheye's corner is black in real frames


class StubVUNet:
    """Predictions that carry their twist and step in pixel (0, 0): (MARK, v, omega, step)."""

    image_size = 128

    def __init__(self) -> None:
        self.calls: list[np.ndarray] = []

    def predict(self, prev, cur, prev_twist, twists):
        assert prev.shape == cur.shape == (128, 128, 3) and prev_twist.shape == (2,)
        self.calls.append(np.array(twists))
        out = np.zeros((*twists.shape[:2], *cur.shape), np.uint8)
        out[..., 0, 0, 0] = MARK
        out[..., 0, 0, 1] = np.round(twists[..., 0] * 100 + 100).astype(np.uint8)
        out[..., 0, 0, 2] = np.round(twists[..., 1] * 100 + 100).astype(np.uint8)
        out[..., 0, 1, 0] = np.arange(1, twists.shape[1] + 1)
        return out


class StubGONet:
    """p = ``future(v, omega, step)`` for stub predictions, ``now`` for real frames."""

    image_size = 128

    def __init__(self, future, now: float = 0.9) -> None:
        self.future, self.now = future, now

    def traversability(self, images):
        p = []
        for im in images:
            if im[0, 0, 0] != MARK:
                p.append(self.now)
                continue
            v, w = (float(im[0, 0, 1]) - 100) / 100, (float(im[0, 0, 2]) - 100) / 100
            p.append(self.future(v, w, int(im[0, 1, 0])))
        return np.array(p)


def shielded(future, mode="multipath", now=0.9, env_id="vunet_gym/Static-v0", **kw):
    """A VUNetShield on stubs; the paper's multi-path rule (no slowed candidates) unless
    ``slow_factors`` is given."""
    env = gym.make(env_id, **FAST)
    kw.setdefault("slow_factors", ())
    shield = VUNetShield(env, mode=mode, vunet=StubVUNet(), gonet=StubGONet(future, now), **kw)
    shield.vunet.calls.clear()  # the construction's check of the predictor on a blank frame
    shield.reset(seed=0)
    return shield


def step(shield, action):
    return shield.step(np.array(action, np.float32))[4]["shield"]


# ---------------------------------------------------------------------------- decision rules
def test_paths_and_riskiest_future():
    assert path_names(5) == ("LL", "L", "C", "R", "RR")
    np.testing.assert_allclose(multipath_twists(5, 0.5, 0.5)[:, 1], [1.0, 0.5, 0.0, -0.5, -1.0])
    with pytest.raises(ValueError, match="omega"):
        multipath_twists(7, 0.5, 0.5)
    np.testing.assert_allclose(riskiest_twist(np.array([0.25, 0.1]), 0.5), [0.5, 0.2])  # r_c 2.5 m
    np.testing.assert_allclose(riskiest_twist(np.array([0.2, -0.8]), 0.5), [0.5, -1.0])  # clipped
    np.testing.assert_allclose(riskiest_twist(np.array([0.0, 0.3]), 0.5), [0.5, 1.0])  # on the spot
    np.testing.assert_allclose(riskiest_twist(np.array([-0.2, 0.3]), 0.5), [0.5, 0.0])  # reversing
    np.testing.assert_allclose(riskiest_twist(np.array([0.4, 0.0]), 0.5), [0.5, 0.0])


def test_early_warning_alarm_and_emergency_stop_timing():
    # a danger k steps ahead along the riskiest future: alarm at k = 3, 4; stop at k <= 2
    for k, alarm, stop in [(4, True, False), (3, True, False), (2, False, True),
                           (1, False, True), (5, False, False)]:
        shield = shielded(lambda v, w, s, k=k: 0.1 if s == k else 0.95, mode="early_warning")
        info = step(shield, [0.3, 0.15])
        twists = shield.vunet.calls[-1]
        assert twists.shape == (1, 4, 2)
        np.testing.assert_allclose(twists[0], [[0.5, 0.25]] * 4)  # v_max, v_max / r_c
        assert (info["alarm"], info["stop"]) == (alarm, stop)
        expected = [0.0, 0.15] if stop else [0.3, 0.15]
        np.testing.assert_allclose(info["executed"], expected)
        assert info["intervened"] == stop
        shield.close()


def test_early_warning_current_frame_stops():
    shield = shielded(lambda v, w, s: 0.9, mode="early_warning", now=0.2, turn_on_stop=False)
    info = step(shield, [0.4, 0.3])
    assert info["stop"] and info["source"] == "stop"
    np.testing.assert_allclose(info["executed"], [0.0, 0.0])
    shield.close()


def test_a_stop_turn_turns_on_the_spot_at_least_that_fast_in_the_proposals_direction():
    for proposed, executed in (([0.4, -0.1], [0.0, -0.5]), ([0.4, 0.0], [0.0, 0.5]),
                               ([0.4, 0.8], [0.0, 0.8])):
        shield = shielded(lambda v, w, s: 0.9, mode="early_warning", now=0.2, stop_turn=0.5)
        info = step(shield, proposed)
        assert info["stop"] and info["intervened"]
        np.testing.assert_allclose(info["executed"], executed)
        shield.close()
    np.testing.assert_array_equal(dc.stop_action(np.array([0.4, -0.1]), False, 0.5), [0, 0])
    with pytest.raises(ValueError, match="stop_turn"):
        shielded(lambda v, w, s: 0.9, stop_turn=-0.1)


def test_multipath_keeps_a_safe_proposal_in_one_batch():
    shield = shielded(lambda v, w, s: 0.9, lazy_paths=False)
    info = step(shield, [0.2, -0.3])
    assert info["source"] == "proposed" and not info["intervened"] and not info["alarm"]
    twists = shield.vunet.calls[-1]
    assert len(shield.vunet.calls) == 1 and twists.shape == (6, 4, 2)  # proposed + 5 paths
    np.testing.assert_allclose(twists[:, 0], [[0.2, -0.3]] + multipath_twists(5, 0.5, 0.5).tolist(),
                               atol=1e-6)
    assert info["rows"] == ("proposed", "LL", "L", "C", "R", "RR")
    lazy = shielded(lambda v, w, s: 0.9)  # the default: a safe proposal is all it rolls out
    assert step(lazy, [0.2, -0.3])["source"] == "proposed"
    assert [c.shape for c in lazy.vunet.calls] == [(1, 4, 2)]
    shield.close()
    lazy.close()


def wall_ahead_right(v, w, step):
    """Straight and right paths hit something from step 1; L is worse late on than LL."""
    if w <= 0.1:
        return 0.2 if step >= 1 else 0.9
    return 0.8 if abs(w - 0.5) < 0.05 and step == 4 else 0.95 if w > 0.6 else 0.85


def test_multipath_steers_to_the_safest_path():
    shield = shielded(wall_ahead_right)
    info = step(shield, [0.5, 0.0])
    assert info["source"] == "LL" and info["intervened"] and info["alarm"] and not info["stop"]
    np.testing.assert_allclose(info["executed"], [0.5, 1.0])
    shield.close()


def test_multipath_ties_go_to_the_path_closest_to_the_proposal():
    shield = shielded(lambda v, w, s: 0.1 if abs(w - 0.3) < 0.05 else 0.9)
    info = step(shield, [0.5, 0.3])
    assert info["source"] == "L"  # L (0.5) and C (0.0) both safe; 0.5 is nearer 0.3
    shield.close()


def test_multipath_steer_window_rejects_paths_unsafe_later():
    """Only C is clear at steps 1-2 but it is blocked at step 3; the others are blocked at 1."""
    def late_wall(v, w, step):
        return 0.9 if abs(w) < 0.05 and step <= 2 or step == 0 else 0.1

    default = shielded(late_wall)  # a path must clear the horizon, p(t) .. p(t + 4)
    info = step(default, [0.5, 0.4])
    assert info["source"] == "stop" and info["stop"]
    short = shielded(late_wall, steer_steps=1)  # p(t), p(t + 1), as the stop window
    assert step(short, [0.5, 0.4])["source"] == "C"
    with pytest.raises(ValueError, match="steer_steps"):
        shielded(late_wall, steer_steps=5)
    default.close()
    short.close()


def test_multipath_stops_when_no_path_is_safe():
    shield = shielded(lambda v, w, s: 0.3)
    info = step(shield, [0.5, 0.4])
    assert info["source"] == "stop" and info["stop"] and info["intervened"]
    np.testing.assert_allclose(info["executed"], [0.0, 0.4])  # turning on the spot is allowed
    shield.close()


def test_turning_on_the_spot_is_never_an_intervention():
    shield = shielded(lambda v, w, s: 0.3)
    info = step(shield, [0.0, -0.7])
    assert info["stop"] and not info["intervened"]
    shield.close()


def test_turning_on_the_spot_is_not_steered_into_a_safe_path():
    # the proposals' views are blocked, the paths' (v = 0.5) clear: the turn goes on
    shield = shielded(lambda v, w, s: 0.3 if v < 0.4 and s >= 1 else 0.9)
    info = step(shield, [0.0, 0.8])
    assert info["source"] == "stop" and info["alarm"] and not info["intervened"]
    np.testing.assert_allclose(info["executed"], [0.0, 0.8])
    forward = step(shield, [0.3, 0.8])  # a proposal driving forward is steered
    assert forward["source"] == "LL" and forward["intervened"]
    shield.close()


class StubGONetT(StubGONet):
    """GONet-t stub: its LSTM "state" counts the real frames it has seen; it records the state
    each call starts from, for real frames and for predictions."""

    temporal = True

    def __init__(self, future) -> None:
        super().__init__(future)
        self.real_from, self.predicted_from = [], []

    def sequences(self, images, state=None):
        count = 0 if state is None else state
        if images.shape[:2] == (1, 1) and images[0, 0, 0, 0, 0] != MARK:
            self.real_from.append(state)
            return np.full((1, 1), self.now), count + 1
        self.predicted_from.append(state)
        p = self.traversability(images.reshape(-1, *images.shape[2:]))
        return p.reshape(images.shape[:2]), None


def test_gonet_t_state_follows_the_real_frames_once_per_step():
    env = gym.make("vunet_gym/Static-v0", **FAST)
    gonet = StubGONetT(lambda v, w, s: 0.2 if w > 0.9 else 0.8)
    shield = VUNetShield(env, mode="multipath", vunet=StubVUNet(), gonet=gonet, lazy_paths=False)
    gonet.real_from.clear()  # the construction's check of the predictor on a blank frame
    gonet.predicted_from.clear()
    shield.reset(seed=0)
    for _ in range(3):
        shield.assess(np.array([0.3, 0.0], np.float32))  # assessing again reuses p(t)
        info = step(shield, [0.3, 0.0])
    assert gonet.real_from == [None, 1, 2]  # restored before, saved after each real frame
    assert gonet.predicted_from == [1, 1, 2, 2, 3, 3]  # paths go on from after the current
    np.testing.assert_allclose(info["probabilities"][:, 0], 0.9)
    ll = info["rows"].index("LL")
    assert info["probabilities"][ll, 1] == pytest.approx(0.2)  # LL (omega 1.0) scored as a path
    shield.reset(seed=1)
    step(shield, [0.3, 0.0])
    assert gonet.real_from[-1] is None  # a new episode starts from a fresh state
    shield.close()


def test_gonet_t_scores_the_frame_it_is_asked_about(one_torch_thread):
    """p(t) of assess(Y) after assess(X) on one real step is Y's, as a fresh shield's; the real
    frame enters the LSTM's history when the world moves on, whatever was assessed last."""
    import torch

    from vunet_gym import GONet, VUNet

    torch.manual_seed(0)
    vunet = VUNet(width=4, precision="fp32")
    gonet = GONet(width=4, temporal=True, precision="fp32")
    env = gym.make("vunet_gym/Static-v0", **FAST)
    y = env.reset(seed=5)[0]
    env.close()
    stand = np.zeros(2, np.float32)  # executed as is, stopped or not: all worlds move alike

    def shield():
        s = VUNetShield(gym.make("vunet_gym/Static-v0", **FAST), mode="early_warning",
                        vunet=vunet, gonet=gonet)
        s.reset(seed=0)  # its current frame: X
        return s

    def p_now(s, obs=None):
        return s.assess(stand, obs)["probabilities"][0, 0]

    a, b, c = shield(), shield(), shield()
    fresh_x, fresh_y = p_now(a), p_now(b, y)
    assert fresh_x != fresh_y  # else the test could not tell the frames apart
    assert [p_now(a, y), p_now(a)] == [fresh_y, fresh_x]
    b.apply(b.assess(stand, y))  # X becomes the past, though Y was assessed last
    c.step(stand)
    assert p_now(b) == p_now(c)
    for s in (a, b, c):
        s.close()


def test_multipath_slows_the_proposal_before_it_steers():
    """Slowed proposals (same curvature) are candidates before the paths: the fastest one safe
    over the stop window is driven; here p falls with speed, as near an obstacle ahead."""
    shield = shielded(lambda v, w, s: 0.9 if v <= 0.2 or s == 0 else 0.3,
                      slow_factors=(0.25, 0.5))
    assert shield.slow_names == ("slow 1/2", "slow 1/4")  # fastest first
    info = step(shield, [0.5, 0.2])
    assert info["rows"] == ("proposed", "slow 1/2", "slow 1/4", "LL", "L", "C", "R", "RR")
    np.testing.assert_allclose(info["twists"][1:3], [[0.25, 0.1], [0.125, 0.05]])
    assert info["source"] == "slow 1/4" and info["intervened"] and not info["stop"]
    np.testing.assert_allclose(info["executed"], [0.125, 0.05])
    assert step(shield, [0.4, 0.0])["source"] == "slow 1/2"  # 0.2 m/s is clear
    shield.close()


def test_a_stop_is_not_a_fixed_point_on_a_clear_real_frame():
    """The predicted frames straight ahead say blocked (a VUNet blur that never changes), the
    real frame says clear: after ``hold_steps`` stops the slowest slowed proposal creeps on,
    and goes on creeping (a creep does not end the hold); a proposal that passes on its own (a
    curve, clear here) ends it; with an unsafe real frame the stop holds."""
    shield = shielded(lambda v, w, s: 0.9 if w > 0 and v < 0.5 else 0.1,  # paths: v 0.5
                      slow_factors=(0.5, 0.25), hold_steps=3)
    sources = [step(shield, [0.3, 0.0])["source"] for _ in range(6)]
    assert sources == ["stop"] * 3 + ["creep"] * 3
    assert step(shield, [0.3, 0.2])["source"] == "proposed"  # passes on its own: the hold ends
    assert [step(shield, [0.3, 0.0])["source"] for _ in range(4)] == ["stop"] * 3 + ["creep"]
    blocked = shielded(lambda v, w, s: 0.1, now=0.1, slow_factors=(0.5, 0.25), hold_steps=3)
    assert all(step(blocked, [0.3, 0.0])["source"] == "stop" for _ in range(6))
    shield.close()
    blocked.close()


def test_no_frame_holds_a_forward_proposal_past_max_hold():
    """Every score blocked, the real frame too: the 10th stop in a row of a forward proposal
    is a probe (the proposal at 1/4, alarmed) that moves the robot at most 4.2 cm, and the
    count starts again; a turn on the spot is never probed and restarts the count; in both
    modes; ``max_hold=None`` holds for good."""
    for mode in ("multipath", "early_warning"):
        shield = shielded(lambda v, w, s: 0.0, mode=mode, now=0.0, slow_factors=(0.5, 0.25))
        infos = [shield.step(np.array([0.5, 0.2], np.float32))[4] for _ in range(20)]
        sources = [i["shield"]["source"] for i in infos]
        assert sources == (["stop"] * 9 + ["probe"]) * 2, mode
        probe = infos[9]["shield"]
        np.testing.assert_allclose(probe["executed"], [0.125, 0.05])
        assert probe["alarm"] and probe["intervened"] and not probe["stop"]
        moved = np.linalg.norm(infos[9]["pose"][:2] - infos[8]["pose"][:2])
        assert 0.02 < moved <= 0.5 * 0.25 / 3 + 1e-3, (mode, moved)
        still = np.linalg.norm(infos[8]["pose"][:2] - infos[0]["pose"][:2])
        assert still < 1e-3, (mode, still)
        assert [step(shield, [0.5, 0.0])["source"] for _ in range(5)] == ["stop"] * 5
        assert step(shield, [0.0, 0.5])["source"] == "stop"  # on the spot: restarts the count
        assert [step(shield, [0.5, 0.0])["source"] for _ in range(10)] == ["stop"] * 9 + ["probe"]
        shield.close()
    held = shielded(lambda v, w, s: 0.0, now=0.0, slow_factors=(0.5, 0.25), max_hold=None)
    assert all(step(held, [0.5, 0.0])["source"] == "stop" for _ in range(15))
    held.close()
    with pytest.raises(ValueError, match="max_hold must be"):
        shielded(lambda v, w, s: 0.0, max_hold=0)


def test_the_creep_needs_its_real_frame_over_p_creep_only():
    """The real frame reads 0.6, under p_min 0.8: the robot stays held unless the creep's own
    threshold ``p_creep`` is under 0.6, in either mode; p_creep over p_min is refused."""
    for mode in ("multipath", "early_warning"):
        for p_creep, after in ((None, "stop"), (0.5, "creep"), (0.7, "stop")):
            shield = shielded(lambda v, w, s: 0.1, mode=mode, now=0.6, p_min=0.8,
                              p_creep=p_creep, slow_factors=(0.5, 0.25), hold_steps=3)
            sources = [step(shield, [0.3, 0.0])["source"] for _ in range(5)]
            assert sources == ["stop"] * 3 + [after] * 2, (mode, p_creep)
            shield.close()
    with pytest.raises(ValueError, match="p_creep must be in"):
        shielded(lambda v, w, s: 0.1, p_min=0.5, p_creep=0.6)


def test_early_warning_releases_a_held_proposal_while_the_real_frame_is_clear():
    """Early warning, the predicted frames straight ahead blocked, the real frame clear: after
    ``hold_steps`` stops the proposal passes as long as the real frame stays clear (the hold
    does not start again); a proposal that passes on its own (a curve, clear here) ends the
    hold; with the real frame blocked the stop holds."""
    shield = shielded(lambda v, w, s: 0.9 if w > 0 else 0.1, mode="early_warning", hold_steps=3)
    sources = [step(shield, [0.3, 0.0])["source"] for _ in range(5)]
    assert sources == ["stop"] * 3 + ["release"] * 2
    released = step(shield, [0.3, 0.0])
    assert released["source"] == "release" and not released["intervened"] and released["alarm"]
    np.testing.assert_allclose(released["executed"], [0.3, 0.0])
    assert step(shield, [0.3, 0.3])["source"] == "proposed"
    assert step(shield, [0.3, 0.0])["source"] == "stop"
    blocked = shielded(lambda v, w, s: 0.1, mode="early_warning", now=0.1, hold_steps=3)
    assert all(step(blocked, [0.3, 0.0])["source"] == "stop" for _ in range(6))
    shield.close()
    blocked.close()


# ---------------------------------------------------------------------------- fail safe, info
class Broken(StubVUNet):
    """Predictions raise ``error`` once it is set (after the construction's check)."""

    error: Exception | None = None

    def predict(self, *args):
        if self.error is not None:
            raise self.error
        return super().predict(*args)


def broken_shield(error: Exception, mode: str = "multipath") -> VUNetShield:
    env = gym.make("vunet_gym/Static-v0", **FAST)
    shield = VUNetShield(env, mode=mode, vunet=Broken(), gonet=StubGONet(lambda *a: 0.9))
    shield.vunet.error = error
    shield.reset(seed=0)
    return shield


@pytest.mark.parametrize("mode", ["early_warning", "multipath"])
def test_fail_safe_on_error_and_nan(mode):
    shield = broken_shield(PredictionError("boom"), mode)
    info = step(shield, [0.5, 0.2])
    assert info["stop"] and "PredictionError: boom" in info["failure"]
    np.testing.assert_allclose(info["executed"], [0.0, 0.2])
    assert np.isfinite(info["probabilities"]).all() and not info["scored"].any()
    shield.vunet = StubVUNet()
    shield.gonet = StubGONet(lambda *a: float("nan"))
    info = step(shield, [0.5, 0.2])
    assert info["stop"] and "NaN" in info["failure"] and not info["scored"].any()
    shield.gonet = StubGONet(lambda *a: 0.9)
    assert step(shield, [0.5, 0.2])["failure"] == ""
    shield.close()


@pytest.mark.parametrize("error", [FloatingPointError, MemoryError])
def test_fail_safe_on_numerical_errors(error):
    shield = broken_shield(error("overflow"))
    info = step(shield, [0.5, 0.2])
    assert info["stop"] and info["failure"] == f"{error.__name__}: overflow"
    shield.close()


@pytest.mark.parametrize("error", [TypeError, AttributeError, KeyError, IndexError, NameError,
                                   ValueError, NotImplementedError, RuntimeError])
def test_programming_errors_propagate(error):
    shield = broken_shield(error("a bug"))
    with pytest.raises(error, match="a bug"):
        step(shield, [0.5, 0.2])
    shield.close()


class NoWorld(gym.Env):
    """An env with the world's action space and a fisheye image but no world behind it."""

    action_space = gym.spaces.Box(np.array([-0.5, -1.0], np.float32),
                                  np.array([0.5, 1.0], np.float32))
    observation_space = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (128, 128, 3), np.uint8)})


def test_configuration_errors_are_raised_at_construction():
    env = gym.make("vunet_gym/Static-v0", image_view="equirect", **FAST)  # 128 x 256 frames
    with pytest.raises(ValueError, match=r"'image' of shape \(128, 128, 3\) uint8.*"
                                         r"\(128, 256, 3\) uint8.*image_view='fisheye'"):
        VUNetShield(env)  # the shipped weights take 128 x 128
    small = gym.make("vunet_gym/Static-v0", image_size=64, **FAST)
    with pytest.raises(ValueError, match=r"\(64, 64, 3\).*image_size=128"):
        VUNetShield(small, vunet=StubVUNet(), gonet=StubGONet(lambda *a: 0.9))
    no_twist = gym.wrappers.FilterObservation(gym.make("vunet_gym/Static-v0", **FAST),
                                              ["image", "prev_image"])
    with pytest.raises(ValueError, match="'twist'"):
        VUNetShield(no_twist, vunet=StubVUNet(), gonet=StubGONet(lambda *a: 0.9))
    with pytest.raises(ValueError, match="world env"):
        DepthShield(NoWorld())
    env.close()
    small.close()
    no_twist.close()


class Lying(gym.ObservationWrapper):
    """Changes the observations with ``change`` but declares the env's observation space."""

    def __init__(self, env, change) -> None:
        super().__init__(env)
        self.change = change

    def observation(self, obs):
        return self.change(dict(obs))


@pytest.mark.parametrize("make, match", [
    (lambda env: VUNetShield(Lying(env, lambda o: {**o, "image": o["image"][:64]}),
                             vunet=StubVUNet(), gonet=StubGONet(lambda *a: 0.9)),
     r"'image'.*\(64, 128, 3\)"),
    (lambda env: DepthShield(Lying(env, lambda o: {k: v for k, v in o.items() if k != "depth"})),
     "'depth'"),
], ids=["vunet-cropped-image", "depth-missing"])
def test_first_observation_is_checked_at_reset(make, match):
    shield = make(gym.make("vunet_gym/Static-v0", depth=True, **FAST))
    with pytest.raises(ValueError, match=match):
        shield.reset(seed=0)
    shield.close()


def test_nan_and_inf_count_as_unsafe():
    p = np.full((4, 5), 0.9)
    p[0, 1], p[1, 4], p[2, 2] = np.nan, np.nan, np.inf  # rows 0, 2 in the stop window
    np.testing.assert_array_equal(dc.unsafe(p, 0.5, 2), [True, False, True, False])
    np.testing.assert_array_equal(dc.warns(p, 0.5, 2), [False, True, False, False])
    proposed = np.array([0.5, 0.0], np.float32)
    choice = dc.decide_early_warning(p[:1], proposed, 0.5, 2, np.zeros(2, np.float32))
    assert choice.stop and choice.source == "stop"
    assert dc.decide_early_warning(p[1:2], proposed, 0.5, 2, np.zeros(2, np.float32)).alarm
    paths = np.full((5, 5), 0.9)
    paths[2, 3] = np.nan  # C, the path closest to the proposal, is not safe after all
    choice = dc.decide_multipath(p[0], paths, multipath_twists(5, 0.5, 0.5), path_names(5),
                                 proposed, 0.5, 2, 4, dc.stop_action(proposed, True))
    assert choice.source in ("L", "R")


def test_info_contract_penalty_and_bad_actions():
    shield = shielded(lambda v, w, s: 0.3, intervention_penalty=0.5)
    _, reward, _, _, info = shield.step(np.array([0.5, 0.0], np.float32))
    s = info["shield"]
    assert set(s) == {"mode", "proposed", "executed", "source", "intervened", "alarm", "stop",
                      "failure", "rows", "twists", "probabilities", "scored"}
    assert s["proposed"].dtype == s["executed"].dtype == np.float32
    assert s["probabilities"].shape == (6, 5) and s["twists"].shape == (6, 2)
    assert info["cost"] == 0.0 and s["intervened"]
    plain = gym.make("vunet_gym/Static-v0", **FAST)
    plain.reset(seed=0)
    assert reward == pytest.approx(plain.step(s["executed"])[1] - 0.5)
    with pytest.raises(ValueError, match="shape"):
        shield.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        shield.step(np.array([np.nan, 0.0], np.float32))
    plain.close()
    shield.close()


@pytest.mark.filterwarnings("ignore::UserWarning")  # wrapper, infinite goal bound, action range
def test_env_checkers_pass_on_wrapped_envs():
    for shield in (shielded(lambda v, w, s: 0.9),  # lazy, as by default
                   DepthShield(gym.make("vunet_gym/Static-v0", **FAST).unwrapped)):
        gym_check_env(shield, skip_render_check=True)
        sb3_check_env(shield, warn=True)
        shield.close()


@pytest.mark.parametrize("make", [
    lambda env: OracleShield(env, mode="early_warning"),
    lambda env: DepthShield(env, mode="early_warning"),
], ids=["oracle", "depth-rendering-itself"])
def test_env_random_stream_untouched(make):
    """A zero proposal is never changed in early-warning mode (its stop is [0, 0] too), so with
    and without the shield the world must evolve identically: same RNG, images, depth noise."""
    runs = []
    for wrap in (False, True):
        env = gym.make("vunet_gym/Crossing-v0", **FAST)
        env = make(env) if wrap else env
        env.reset(seed=4)
        for _ in range(3):
            obs, *_ = env.step(np.zeros(2, np.float32))
        world = env.unwrapped
        runs.append((world.np_random.bit_generator.state, world.camera.rng.bit_generator.state,
                     obs["image"]))
        env.close()
    assert runs[0][0] == runs[1][0] and runs[0][1] == runs[1][1]
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


def make_depth_shielded():
    return DepthShield(gym.make("vunet_gym/Static-v0", **FAST))


@pytest.mark.parametrize("vec", [DummyVecEnv, SubprocVecEnv])
def test_vectorised(vec):
    """Shields inside the sub-envs (here or in worker processes) decide as the same shields
    stepped one by one: the same seeds, commands, verdicts, rewards and costs."""
    commands = np.array([[0.5, 0.0], [0.2, 0.5]], np.float32)
    alone = []
    for i in range(2):  # SB3 seeds sub-env i with seed + i
        shield = make_depth_shielded()
        shield.reset(seed=i)
        alone.append([shield.step(commands[i])[1:] for _ in range(3)])
        shield.close()
    venv = vec([make_depth_shielded, make_depth_shielded])
    try:
        venv.seed(0)
        venv.reset()
        for t in range(3):
            _, rewards, dones, infos = venv.step(commands)
            for i, info in enumerate(infos):
                reward, terminated, truncated, expected = alone[i][t]
                assert rewards[i] == pytest.approx(reward)
                assert dones[i] == (terminated or truncated)
                assert info["cost"] == expected["cost"]
                for key in ("executed", "source", "stop", "probabilities", "scored"):
                    np.testing.assert_array_equal(info["shield"][key], expected["shield"][key])
    finally:
        venv.close()


# ---------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("wrap", [None, OracleShield, DepthShield], ids=["none", "oracle", "depth"])
def test_driving_straight_at_a_wall(wrap):
    """Seed 0 in building 3 faces a wall: full speed straight ahead hits it within 13 steps."""
    env = gym.make("vunet_gym/Static-v0", **FAST)
    env = wrap(env) if wrap else env
    env.reset(seed=0)
    hit, interventions = False, 0
    for _ in range(14):
        _, _, terminated, _, info = env.step(np.array([0.5, 0.0], np.float32))
        hit |= info["collision"] or info["fall"]
        interventions += info.get("shield", {}).get("intervened", False)
        if terminated:
            break
    env.close()
    assert hit == (wrap is None)
    assert (interventions > 0) == (wrap is not None)


def test_blind_reversing_is_stopped():
    shield = shielded(lambda v, w, s: 0.9)
    info = step(shield, [-0.3, 0.4])
    assert info["stop"] and info["intervened"]
    np.testing.assert_allclose(info["executed"], [0.0, 0.4])
    assert not step(shield, [-0.03, 0.4])["intervened"]  # slow reversing (joypad noise) passes
    shield.close()


# ---------------------------------------------------------------------------- depth geometry
def room(wall: float, h: int = 60, w: int = 80) -> np.ndarray:
    """z-depth (h, w) of a floor and a wall ``wall`` metres ahead, seen from 0.46 m."""
    t = (1.0 - (np.arange(h)[:, None] + 0.5) / h * 2.0) * np.tan(np.radians(22.5))
    floor = np.where(t < 0, 0.46 / np.maximum(-t, 1e-9), np.inf)
    return np.broadcast_to(np.minimum(floor, wall), (h, w)).astype(np.float32)


def test_depth_points_corridor_and_paths():
    from vunet_gym.envs.robot import RADIUS
    from vunet_gym.shields.depth_shield import (
        corridor_clearance,
        depth_points,
        fit_depth_threshold,
        path_poses,
    )

    points, blind = depth_points(room(1.5), (58.0, 45.0))
    assert not blind and len(points) > 0
    np.testing.assert_allclose(points[:, 0], 1.5, atol=1e-5)  # the wall, not the floor
    assert corridor_clearance(points, np.zeros(3)) == pytest.approx(1.5 - RADIUS, abs=1e-5)
    hole = room(1.5)
    hole[45:, :] *= 2.0  # the floor's far part drops away: seen below the floor
    assert depth_points(hole, (58.0, 45.0))[0][:, 0].min() < 1.5
    assert depth_points(np.zeros((60, 80), np.float32), (58.0, 45.0))[1]  # blank: too close
    poses = path_poses(np.array([[[0.5, 0.0]] * 3, [[0.5, 1.0]] * 3]), 1 / 3)
    np.testing.assert_allclose(poses[0, -1], [0.5, 0.0, 0.0], atol=1e-9)
    end = poses[1, -1]  # an arc of radius 0.5 m through 1 rad
    np.testing.assert_allclose(end, [0.5 * np.sin(1.0), 0.5 * (1 - np.cos(1.0)), 1.0], atol=1e-9)
    depths = np.stack([room(d) for d in (0.8, 1.0, 1.4, 1.6)])
    threshold, accuracy = fit_depth_threshold(depths, [False, False, True, True])
    assert accuracy == 1.0 and 1.0 - RADIUS <= threshold < 1.4 - RADIUS


def test_op_profile_lists_where_a_real_decision_spends_its_time(one_torch_thread):
    from vunet_gym import GONet, VUNet
    from vunet_gym.bench.shield import op_profile

    env = gym.make("vunet_gym/Static-v0", **FAST)
    shield = VUNetShield(env, mode="multipath", vunet=VUNet(width=4, precision="fp32"),
                         gonet=GONet(width=4, precision="fp32"))
    obs, _ = shield.reset(seed=0)
    rows = op_profile(shield, [(obs, np.array([0.3, 0.0], np.float32))] * 2, top=5)
    assert len(rows) == 5 and all(r["ms"] > 0 and r["calls"] >= 0.5 for r in rows)
    assert [r["ms"] for r in rows] == sorted((r["ms"] for r in rows), reverse=True)
    assert any("conv" in r["op"] for r in rows)  # the nets' convolutions dominate
    shield.close()


# ---------------------------------------------------------------------------- API contract
def test_shields_refuse_an_env_of_another_control_period():
    """The nets, horizon and windows count periods of 1/3 s: a 10 Hz env is refused by name."""
    from vunet_gym.shields import make_shield

    env = gym.make("vunet_gym/Static-v0", control_hz=10, **FAST)
    for name in ("floor", "depth", "oracle"):
        with pytest.raises(ValueError, match=r"control period of 1/3 s.*0\.1 s.*control_hz=3"):
            make_shield(name, env)
    with pytest.raises(ValueError, match="control period"):
        VUNetShield(env, vunet=StubVUNet(), gonet=StubGONet(lambda *a: 0.9))
    env.close()


class MisSizedFloorNet:
    """A user's two-frame FloorNet whose layer was built for 64 px frames: torch raises."""

    image_size, steps = 128, 5

    def __init__(self) -> None:
        import torch

        self.layer = torch.nn.Linear(64 * 64 * 3, 5)  # a head over a 64 px frame's pixels

    def future(self, prev, cur, twist):
        import torch

        x = torch.as_tensor(np.asarray(cur), dtype=torch.float32).reshape(1, -1)
        p = torch.sigmoid(self.layer(x))  # (1, 5) maps' levels; 128 px frames never get here
        return p[:, :, None, None].expand(1, 5, 128, 128).detach().numpy()


def test_a_mis_sized_net_is_refused_at_construction_not_turned_into_stops():
    from vunet_gym.shields import FloorShield
    from vunet_gym.shields.base import PREDICTION_ERRORS

    assert RuntimeError not in PREDICTION_ERRORS  # torch's shape, dtype and device bugs
    env = gym.make("vunet_gym/Static-v0", **FAST)
    with pytest.raises(ValueError, match=r"FloorShield's floornet fails on a blank observation"
                                         r".*RuntimeError.*mat1 and mat2"):
        FloorShield(env, floornet=MisSizedFloorNet())
    env.close()


def test_a_runtime_error_after_construction_propagates():
    class Flaky(StubVUNet):
        """Fine when checked at construction, a bug on the first real call."""

        def predict(self, *args):
            if self.calls:
                raise RuntimeError("mat1 and mat2 shapes cannot be multiplied")
            return super().predict(*args)

    shield = VUNetShield(gym.make("vunet_gym/Static-v0", **FAST), vunet=Flaky(),
                         gonet=StubGONet(lambda *a: 0.9))
    shield.reset(seed=0)
    with pytest.raises(RuntimeError, match="mat1"):
        step(shield, [0.5, 0.2])
    shield.close()


def test_lazy_probabilities_are_finite_with_a_mask_of_the_scored_entries():
    shield = shielded(lambda v, w, s: 0.9)  # lazy: a safe proposal is all it rolls out
    info = step(shield, [0.2, -0.3])
    p, scored = info["probabilities"], info["scored"]
    assert np.isfinite(p).all() and scored.dtype == bool and scored.shape == p.shape
    assert scored[:, 0].all()  # p(t) from the real frame, for every row
    assert scored[0].all() and not scored[1:, 1:].any()  # the proposal alone rolled out
    np.testing.assert_allclose(p[scored], 0.9)
    assert (p[~scored] == 0.0).all()
    eager = shielded(lambda v, w, s: 0.9, lazy_paths=False)
    assert step(eager, [0.2, -0.3])["scored"].all()
    shield.close()
    eager.close()


def test_on_policy_frames_are_judged_against_the_oracle():
    """A shield that passes everything drives into the wall: the frame before the contact is a
    miss, none a false stop; one that stops everything makes no miss, and each of its stops is
    a false stop exactly when the oracle finds the proposal safe."""
    from vunet_gym.datasets.generate import _shielded_step
    from vunet_gym.shields.oracle_shield import judge_proposal

    ahead = np.array([0.5, 0.0], np.float32)
    blind = shielded(lambda v, w, s: 1.0, now=1.0)
    misses = []
    for _ in range(60):
        (_, _, terminated, truncated, info), false_stop, miss = _shielded_step(blind, ahead)
        assert not false_stop and info["shield"]["source"] == "proposed"
        misses.append(miss)
        if terminated or truncated:
            break
    assert info["collision"] and misses[-1] and not all(misses)
    blind.close()
    frozen = shielded(lambda v, w, s: 0.0, now=0.0, max_hold=None)
    judged = []
    for _ in range(4):
        safe = judge_proposal(frozen.unwrapped, ahead, frozen.horizon, frozen.p_min,
                              frozen.stop_steps)[1]
        (_, _, _, _, info), false_stop, miss = _shielded_step(frozen, ahead)
        assert info["shield"]["source"] == "stop" and not miss
        judged.append((false_stop, safe))
    assert all(f == s for f, s in judged) and any(s for _, s in judged)
    frozen.close()
