"""The floor shield's near-field memory: remembered maps move with the robot's odometry, cover
only the near field, fade and are forgotten after their periods, and keep the shield from
driving into an obstacle its net stops seeing close up."""

import gymnasium as gym
import numpy as np
import pytest

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym.envs.constants import CAMERA_HEIGHT
from vunet_gym.envs.lens import project_fisheye
from vunet_gym.shields.floor_memory import FloorMemory
from vunet_gym.shields.floor_shield import FloorShield

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def pixel(x: float, y: float = 0.0) -> tuple[int, int]:
    """(row, col) of the lens pixel seeing the floor point (x forward, y left) metres."""
    u, v = project_fisheye(np.array([x, y, -CAMERA_HEIGHT]))
    return int(round(v)), int(round(u))


def floor_with_obstacle(x: float, y: float = 0.0) -> np.ndarray:
    """(128, 128) floor map, all floor but 3 x 3 pixels around the floor point (x, y) m."""
    floor = np.ones((128, 128), np.float32)
    r, c = pixel(x, y)
    floor[r - 1:r + 2, c - 1:c + 2] = 0.0
    return floor


def test_a_remembered_obstacle_stays_where_it_is_on_the_floor():
    """Seen 0.5 m ahead, then 0.3 m/s for a period (0.1 m): 0.4 m ahead now, not 0.5 m; after a
    eighth of a turn left on the spot it lies 45 degrees to the robot's right."""
    memory = FloorMemory(128, steps=3, reach=0.6, fade=1.0)
    memory.remember(floor_with_obstacle(0.5), np.array([0.3, 0.0]))
    here = memory.recall()
    assert here.shape == (128, 128) and here.dtype == np.float32 and len(memory) == 1
    assert here[pixel(0.4)] < 0.5 and here[pixel(0.55)] == 1.0 and here[pixel(0.5)] == 1.0
    memory.remember(None, np.array([0.0, np.pi / 4 * 3]))  # pi / 4 in one period of 1/3 s
    turned = memory.recall()
    right = pixel(0.4 * np.cos(np.pi / 4), -0.4 * np.sin(np.pi / 4))
    assert turned[right] < 0.5 and turned[pixel(0.4)] == 1.0 and len(memory) == 1


def test_the_memory_covers_the_near_field_and_forgets_after_its_periods():
    near = FloorMemory(128, steps=2, reach=0.6, fade=1.0)
    wide = FloorMemory(128, steps=2, reach=1.5, fade=1.0)
    faded = FloorMemory(128, steps=2, reach=1.5, fade=0.5)
    for memory in (near, wide, faded):
        memory.remember(floor_with_obstacle(1.0), np.zeros(2))
    assert near.recall()[pixel(1.0)] == 1.0 and wide.recall()[pixel(1.0)] == 0.0
    assert faded.recall()[pixel(1.0)] == pytest.approx(0.5)  # 1 - (1 - 0) 0.5 ** 1
    for memory in (wide, faded):
        memory.remember(np.ones((128, 128)), np.zeros(2))
    assert wide.recall()[pixel(1.0)] == 0.0  # still one of the last two maps
    assert faded.recall()[pixel(1.0)] == pytest.approx(0.75)  # two periods old
    wide.remember(np.ones((128, 128)), np.zeros(2))
    assert wide.recall()[pixel(1.0)] == 1.0 and len(wide) == 2  # forgotten
    bad = floor_with_obstacle(0.5)
    bad[0, 0] = np.nan
    wide.clear()
    wide.remember(bad, np.zeros(2))
    assert len(wide) == 0 and (wide.recall() == 1.0).all()  # a failed map is not kept
    with pytest.raises(ValueError, match="must be \\(128, 128\\)"):
        wide.remember(np.ones((64, 64)), np.zeros(2))
    with pytest.raises(ValueError, match="steps"):
        FloorMemory(128, steps=0)
    with pytest.raises(ValueError, match="reach"):
        FloorMemory(128, reach=0.0)
    with pytest.raises(ValueError, match="fade"):
        FloorMemory(128, fade=0.0)


class SwitchableFloorNet:
    """A two-frame FloorNet stand-in that returns ``maps`` (S, S), the same for every step."""

    image_size, steps = 128, 5

    def __init__(self) -> None:
        self.maps = np.ones((128, 128), np.float32)

    def future(self, prev, cur, twist) -> np.ndarray:
        return np.repeat(self.maps[None, None], self.steps, axis=1)


@pytest.mark.parametrize("mode", ["multipath", "early_warning"])
def test_the_shield_remembers_an_obstacle_its_net_stops_seeing(mode):
    """The net sees an obstacle 0.45 m ahead, then, a period later, reads it as floor: with the
    memory the proposal is still not let through; without it, it is; a new episode forgets."""
    env = gym.make("vunet_gym/Static-v0", buildings=[3], max_episode_steps=5)
    go = np.array([0.5, 0.0], np.float32)
    sources = {}
    for steps in (3, 0):
        net = SwitchableFloorNet()
        shield = FloorShield(env, mode=mode, floornet=net, memory_steps=steps)
        shield.reset(seed=0)
        net.maps = floor_with_obstacle(0.45)
        first = shield.assess(go)
        assert first["intervened"] or first["alarm"]
        shield.apply(first)
        net.maps = np.ones((128, 128), np.float32)
        second = shield.assess(go)
        sources[steps] = (second["source"], second["alarm"])
        shield.reset(seed=0)
        assert shield.assess(go)["source"] == "proposed"
    assert sources[0] == ("proposed", False)
    assert sources[3] != ("proposed", False)
    with pytest.raises(ValueError, match="memory_steps"):
        FloorShield(env, floornet=SwitchableFloorNet(), memory_steps=-1)
    env.close()
