"""Dense ground truth: the drivable-floor label of the front lens and the free distance ahead,
checked against the building plan and the camera model on a handful of placed views."""

import numpy as np
import pytest

from vunet_gym.envs.building import DROP, FREE, OBSTACLE, generate_building
from vunet_gym.envs.camera import project_fisheye
from vunet_gym.envs.constants import CAMERA_HEIGHT, ROBOT_RADIUS
from vunet_gym.envs.crowd import PERSON_RADIUS
from vunet_gym.envs.traversability import free_distance
from vunet_gym.envs.world_env import StaticEnv

SIZE = 128


def pixel_of_floor_point(distance: float, lateral: float = 0.0) -> tuple[int, int]:
    """(row, col) of the lens pixel that sees the floor ``distance`` m ahead of the camera and
    ``lateral`` m to its left."""
    u, v = project_fisheye(np.array([distance, lateral, -CAMERA_HEIGHT]), SIZE)
    return int(round(v)), int(round(u))


def facing(plan, value: int, near: float, far: float, rng) -> tuple[float, float, float, float]:
    """A pose (x, y, yaw) with open floor just ahead and the first non-free cell straight ahead
    (``value``: OBSTACLE or DROP) between ``near`` and ``far`` metres from the robot's centre;
    also returns that distance."""
    for _ in range(20000):
        x, y = plan.sample_free(rng, 0.35)
        yaw = float(rng.uniform(-np.pi, np.pi))
        r = np.arange(0.0, far + 0.5, 0.01)
        cells = plan.cell_values(np.stack([x + np.cos(yaw) * r, y + np.sin(yaw) * r], 1))
        hit = int(np.argmax(cells != FREE))
        if cells[hit] == value and near <= r[hit] <= far:
            side = plan.free_clearance(np.array([[x + np.cos(yaw) * 0.4,
                                                  y + np.sin(yaw) * 0.4]]))[0]
            if side > 0.3:
                return x, y, yaw, float(r[hit])
    raise AssertionError("no such pose found")


@pytest.fixture(scope="module")
def env():
    e = StaticEnv(floor_labels=True)
    e.reset(seed=0)
    yield e
    e.close()


def view(env, building: int, x: float, y: float, yaw: float):
    world = env.unwrapped
    if world.plan.seed != building:
        world.reset(seed=0, options={"building": building})
    return world.place_robot(x, y, yaw)


def test_open_floor_ahead_is_floor_and_a_wall_hides_what_lies_behind_it(env):
    rng = np.random.default_rng(0)
    plan = generate_building(3)
    x, y, yaw, wall = facing(plan, OBSTACLE, 1.0, 1.6, rng)
    _, info = view(env, 3, x, y, yaw)
    floor = info["floor"]
    assert floor.dtype == bool and floor.shape == (SIZE, SIZE)
    for d in (0.3, 0.5, wall - 0.25):  # open floor in front of the obstacle
        assert floor[pixel_of_floor_point(d)], d
    behind = wall + 0.5  # the obstacle's pixels, or floor it occludes: never drivable floor
    assert not floor[pixel_of_floor_point(behind)]
    assert not floor[:SIZE // 2 - 2].any()  # nothing at or above the horizon is floor
    assert info["free_distance"] == pytest.approx(wall - ROBOT_RADIUS, abs=0.06)


def test_a_pit_is_not_floor(env):
    for building in range(40):
        plan = generate_building(building)
        if plan.drops:
            break
    rng = np.random.default_rng(1)
    x, y, yaw, edge = facing(plan, DROP, 0.9, 1.5, rng)
    _, info = view(env, building, x, y, yaw)
    assert info["floor"][pixel_of_floor_point(0.4)]
    assert not info["floor"][pixel_of_floor_point(edge + 0.15)]  # inside the pit
    assert info["free_distance"] == pytest.approx(edge - ROBOT_RADIUS, abs=0.06)


def test_free_distance_counts_people_and_caps_at_the_range():
    plan = generate_building(3)
    rng = np.random.default_rng(2)
    x, y = plan.sample_free(rng, 0.35)
    pose = np.array([x, y, 0.0])
    clear = free_distance(plan, pose, np.zeros((0, 2)))
    person = np.array([[x + 0.8, y]])
    with_person = free_distance(plan, pose, person)
    assert with_person == pytest.approx(min(clear, 0.8 - ROBOT_RADIUS - PERSON_RADIUS), abs=0.03)
    assert free_distance(plan, pose, np.zeros((0, 2)), max_range=0.05) <= 0.05
