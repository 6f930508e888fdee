"""The one-shot future floor maps and ``FloorShield``: the two-frame FloorNet's contract, the
future footprints against the camera model, the reprojected training targets, and the shield's
decisions on maps with a known obstacle."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym import FloorNet
from vunet_gym.datasets.readers import IGNORE, future_floor_targets
from vunet_gym.envs.constants import CAMERA_HEIGHT, CONTROL_PERIOD
from vunet_gym.envs.lens import project_fisheye
from vunet_gym.models.floornet import FloorNetModel
from vunet_gym.models.footprint import path_masks, swept_masks
from vunet_gym.shields.floor_shield import (
    FLOOR_P_MIN,
    FLOOR_WEIGHTS,
    FloorShield,
    path_probabilities,
)
from vunet_gym.shields.registry import default_p_min

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def pixel(x: float, y: float) -> tuple[int, int]:
    """(row, col) of the lens pixel seeing the floor point (x forward, y left) metres."""
    u, v = project_fisheye(np.array([x, y, -CAMERA_HEIGHT]))
    return int(round(v)), int(round(u))


def maps_with_obstacle(x: float, steps: int = 5) -> np.ndarray:
    """(steps, S, S) floor maps, all floor but the pixel that sees the floor x m ahead."""
    maps = np.ones((steps, 128, 128), np.float32)
    maps[(slice(None), *pixel(x, 0.0))] = 0.0
    return maps


class StubFloorNet:
    """A two-frame FloorNet stand-in that returns fixed maps."""

    image_size, steps = 128, 5

    def __init__(self, maps: np.ndarray) -> None:
        self.maps = maps

    def future(self, prev, cur, twist) -> np.ndarray:
        return self.maps[None]


def test_future_floornet_contract_and_bad_inputs():
    torch.manual_seed(0)
    net = FloorNet(FloorNetModel(4, 128, frames=2, steps=5), precision="fp32")
    frames = np.random.default_rng(0).integers(0, 256, (2, 128, 128, 3), dtype=np.uint8)
    twist = np.array([[0.3, 0.1], [0.0, -0.5]], np.float32)
    p = net.future(frames, frames[::-1], twist)
    assert p.shape == (2, 5, 128, 128) and p.dtype == np.float32 and net.steps == 5
    assert ((p >= 0) & (p <= 1)).all()
    np.testing.assert_allclose(net.future(frames[0], frames[1], twist[0]), p[:1], atol=1e-5)
    assert not np.allclose(net.future(frames[0], frames[1], twist[1]), p[:1])  # twist is read
    with pytest.raises(ValueError, match="must match"):
        net.future(frames, frames, twist[:1])
    with pytest.raises(ValueError, match="twist"):
        net.future(frames[0], frames[1], np.array([0.3]))
    with pytest.raises(ValueError, match="2-frame FloorNet"):
        FloorNet(width=4).future(frames[0], frames[1], twist[0])
    with pytest.raises(ValueError, match="1-frame FloorNet"):
        net.floor(frames)


def test_future_footprints_lie_where_the_current_view_sees_them():
    """Straight at 0.5 m/s, period k + 1 sweeps disc centres 0.167 k .. 0.167 (k + 1) + 0.1 m
    (disc radius 0.206 m): a marker 1.0 m ahead is only in the last period's footprint (k = 4:
    centres 0.67 .. 0.93 m), and k = 0 is the one-period footprint; a hard left turn never
    reaches it."""
    straight, left = path_masks(np.array([[0.5, 0.0], [0.5, 1.0]]), 5)
    np.testing.assert_array_equal(straight[0], swept_masks(np.array([[0.5, 0.0]]))[0])
    r, c = pixel(1.0, 0.0)
    assert [bool(m[r, c]) for m in straight] == [False, False, False, False, True]
    assert not left[:, r, c].any()
    assert all(straight[k].sum() > 0 for k in range(5))


def test_targets_reproject_the_future_label_into_the_current_view():
    """The robot drives 0.5 m straight between frames t and t + 1: an obstacle that frame
    t + 1 sees 0.5 m ahead is 1.0 m ahead in frame t's target; floor the robot drives over
    (behind frame t + 1's lens) carries no label; a fixed robot's targets are its labels."""
    floor = np.ones((2, 128, 128), bool)
    r, c = pixel(0.5, 0.0)
    floor[1, r - 1:r + 2, c - 1:c + 2] = False
    moving = future_floor_targets(floor, np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]), 0, 3)
    assert moving.shape == (3, 128, 128) and moving.dtype == np.uint8
    assert moving[1][pixel(1.0, 0.0)] == 0 and moving[1][pixel(1.5, 0.0)] == 1
    assert moving[1][pixel(0.25, 0.0)] == IGNORE
    assert (moving[2] == IGNORE).all()  # past the episode's end
    np.testing.assert_array_equal(moving[0], floor[0])
    fixed = future_floor_targets(floor, np.zeros((2, 3)), 0, 2)
    seen = fixed[1] != IGNORE
    np.testing.assert_array_equal(fixed[1][seen], floor[1][seen])


def test_path_probabilities_count_only_the_floor_each_path_sweeps():
    twists = np.array([[0.5, 0.0], [0.5, 1.0], [0.0, 0.5]])
    p = path_probabilities(maps_with_obstacle(1.0), twists)
    assert p.shape == (3, 5)
    np.testing.assert_array_equal(p[0], [1, 1, 1, 1, 0])  # reached in the last period only
    np.testing.assert_array_equal(p[1:], 1.0)  # turning away; turning on the spot


def test_the_shield_slows_a_proposal_down_before_the_obstacle():
    """An obstacle 0.50 m ahead: the proposal (0.5 m/s) and its half (0.25 m/s) reach it
    within the stop window p(t), p(t + 1); a quarter of it (0.125 m/s) does not."""
    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=5)
    shield = FloorShield(env, floornet=StubFloorNet(maps_with_obstacle(0.50)))
    shield.reset(seed=0)
    verdict = shield.assess(np.array([0.5, 0.0], np.float32))
    assert verdict["source"] == "slow 1/4" and verdict["alarm"]
    np.testing.assert_allclose(verdict["executed"], [0.125, 0.0])
    far = FloorShield(env, floornet=StubFloorNet(maps_with_obstacle(2.0)))
    far.reset(seed=0)
    clear = far.assess(np.array([0.5, 0.0], np.float32))
    assert clear["source"] == "proposed" and not clear["alarm"]
    with pytest.raises(ValueError, match="lookahead"):
        FloorShield(env, floornet=StubFloorNet(maps_with_obstacle(2.0)), lookahead=-0.1)
    with pytest.raises(ValueError, match="maps"):
        FloorShield(env, floornet=StubFloorNet(maps_with_obstacle(2.0)), horizon=5)
    env.close()


def test_each_mode_loads_its_own_shipped_net():
    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=5)
    for mode, width in (("multipath", 24), ("early_warning", 24)):
        net = FloorShield(env, mode=mode).floornet
        assert FLOOR_WEIGHTS[mode].startswith("floornet-future")
        assert net.model.config["width"] == width and net.steps == 5
    env.close()


def test_the_shield_loads_a_weights_file_in_place_of_the_shipped_one(tmp_path):
    import shutil

    from vunet_gym.provenance import shipped_weights

    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=5)
    path = tmp_path / "mine.safetensors"
    shutil.copy(shipped_weights("floornet-future"), path)
    shutil.copy(shipped_weights("floornet-future").with_suffix(".json"), path.with_suffix(".json"))
    mine = FloorShield(env, mode="multipath", weights=str(path))  # the narrow net, multi-path
    assert mine.floornet.model.config["width"] == 16
    mine.reset(seed=0)
    shipped = FloorShield(env, mode="early_warning", floornet=FloorNet.from_pretrained(
        shipped_weights("floornet-future"), precision="fp32"))
    obs, _ = shipped.reset(seed=0)
    assert np.array_equal(mine.floornet.future(obs["prev_image"], obs["image"], obs["twist"]),
                          shipped.floornet.future(obs["prev_image"], obs["image"], obs["twist"]))
    with pytest.raises(ValueError, match="weights must be a .safetensors file"):
        FloorShield(env, weights=str(tmp_path / "mine.pt"))
    env.close()


def test_each_mode_runs_at_its_own_threshold():
    """Every floor pixel at 0.75: under multi-path's 0.8 the proposal is unsafe, over early
    warning's 0.7 it passes; a p_min given overrides the mode's."""
    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=5)
    dim = StubFloorNet(np.full((5, 128, 128), 0.75, np.float32))
    proposal = np.array([0.5, 0.0], np.float32)
    sources = {}
    for mode, p_min in (("multipath", None), ("early_warning", None), ("early_warning", 0.8)):
        shield = FloorShield(env, mode=mode, floornet=dim, p_min=p_min)
        assert shield.p_min == (FLOOR_P_MIN[mode] if p_min is None else p_min)
        assert default_p_min("floor", mode) == FLOOR_P_MIN[mode]
        shield.reset(seed=0)
        sources[mode, p_min] = shield.assess(proposal)["source"]
    assert sources["multipath", None] != "proposed"
    assert sources["early_warning", None] == "proposed"
    assert sources["early_warning", 0.8] != "proposed"
    assert default_p_min("vunet", "early_warning") == 0.5  # the paper's, in every mode
    env.close()


def test_slowing_keeps_the_proposal_reach_until_a_hold():
    """An obstacle 0.40 m ahead, inside the proposal's first-period footprint: slowed to 1/4,
    the robot's own footprint would clear it for two periods, but a slowed row keeps the
    proposal's reach, so the shield stops; after ``hold_steps`` stops in a row the slowed rows
    get their own reach back and the robot moves on at 1/4 speed."""
    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=20)
    maps = StubFloorNet(maps_with_obstacle(0.40))
    own = FloorShield(env, floornet=maps, keep_reach=False)
    own.reset(seed=0)
    assert own.assess(np.array([0.5, 0.0], np.float32))["source"] == "slow 1/4"
    shield = FloorShield(env, floornet=maps, hold_steps=3)
    shield.reset(seed=0)
    _, twists = shield.candidates(np.array([0.5, 0.0]))
    dt = CONTROL_PERIOD
    np.testing.assert_allclose(shield.lookaheads(twists[:, 0]),
                               [0.1, 0.1 + 0.25 * dt, 0.1 + 0.375 * dt, 0.1, 0.1, 0.1, 0.1, 0.1])
    sources = [shield.step(np.array([0.5, 0.0], np.float32))[4]["shield"]["source"]
               for _ in range(4)]
    assert sources == ["stop", "stop", "stop", "slow 1/4"]
    warning = FloorShield(env, mode="early_warning", floornet=maps)
    warning.reset(seed=0)
    _, twists = warning.candidates(np.array([0.5, 0.0]))
    np.testing.assert_allclose(warning.lookaheads(twists[:, 0]), [0.1, 0.1])  # riskiest, creep
    env.close()


def test_early_warning_creeps_out_of_a_hold_its_real_frame_clears_at_a_quarter_speed():
    """An obstacle 0.40 m ahead: the riskiest future (0.5 m/s) reaches it in its first period,
    a quarter of the proposal (0.125 m/s) does not. After ``hold_steps`` stops the robot creeps
    on at 1/4 speed, and goes on creeping (the hold does not start again); an obstacle 0.30 m
    ahead, within the creep's first period, holds it; without slowed rows there is no creep."""
    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=20)
    proposal = np.array([0.5, 0.0], np.float32)
    shield = FloorShield(env, mode="early_warning",
                         floornet=StubFloorNet(maps_with_obstacle(0.40)), hold_steps=3)
    shield.reset(seed=0)
    verdicts = [shield.step(proposal)[4]["shield"] for _ in range(5)]
    assert verdicts[0]["rows"] == ("riskiest", "creep")
    assert [v["source"] for v in verdicts] == ["stop"] * 3 + ["creep"] * 2
    assert verdicts[3]["intervened"] and not verdicts[3]["stop"]
    np.testing.assert_allclose(verdicts[3]["executed"], [0.125, 0.0])
    for x, factors in ((0.30, (0.5, 0.25)), (0.40, ())):
        held = FloorShield(env, mode="early_warning",
                           floornet=StubFloorNet(maps_with_obstacle(x)), hold_steps=3,
                           slow_factors=factors)
        held.reset(seed=0)
        assert all(held.step(proposal)[4]["shield"]["source"] == "stop" for _ in range(5))
    env.close()


def test_steered_paths_keep_a_margin_the_proposal_does_not():
    """A marker 0.20 m left of the L path's arc (radius 1 m): outside the disc (0.176 m), so
    the path is clear with no margin, inside it with 0.05 m. The shield widens only its own
    paths, and only until a hold: the proposal, its slowed rows, a path the driver itself
    proposes and early warning's row keep the disc."""
    s = 0.1  # metres along the arc
    x, y = np.sin(s) - 0.2 * np.sin(s), (1 - np.cos(s)) + 0.2 * np.cos(s)
    maps = np.ones((5, 128, 128), np.float32)
    maps[(slice(None), *pixel(x, y))] = 0.0
    left = np.array([[0.5, 0.5]])
    assert path_probabilities(maps, left, margin=0.0).min() == 1.0
    assert path_probabilities(maps, left, margin=0.05)[0, 0] == 0.0
    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=5)
    shield = FloorShield(env, floornet=StubFloorNet(maps), steer_margin=0.05)
    _, twists = shield.candidates(np.array([0.5, 0.0]))  # C is the proposal
    np.testing.assert_allclose(shield.margins(twists[:, 0]), [0, 0, 0, .05, .05, 0, .05, .05])
    _, twists = shield.candidates(np.array([0.5, 0.5]))  # L is
    np.testing.assert_allclose(shield.margins(twists[:, 0]), [0, 0, 0, .05, 0, .05, .05, .05])
    warning = FloorShield(env, mode="early_warning", floornet=StubFloorNet(maps),
                          steer_margin=0.05)
    _, twists = warning.candidates(np.array([0.5, 0.0]))
    np.testing.assert_allclose(warning.margins(twists[:, 0]), [0.0, 0.0])  # riskiest, creep
    held = FloorShield(env, floornet=StubFloorNet(maps_with_obstacle(0.40)), steer_margin=0.05,
                       hold_steps=3)
    held.reset(seed=0)
    for _ in range(3):  # every row reaches the obstacle 0.40 m ahead: stops
        assert held.step(np.array([0.5, 0.0], np.float32))[4]["shield"]["source"] == "stop"
    _, twists = held.candidates(np.array([0.5, 0.0]))  # after a hold, as the kept reach
    np.testing.assert_allclose(held.margins(twists[:, 0]), 0.0)
    with pytest.raises(ValueError, match="steer_margin"):
        FloorShield(env, floornet=StubFloorNet(maps), steer_margin=-0.01)
    env.close()
