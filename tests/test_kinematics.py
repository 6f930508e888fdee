"""The kinematic physics (the default) against geometry and the 240 Hz dynamic reference."""

import numpy as np
import pytest

from vunet_gym.envs.building import Box
from vunet_gym.envs.constants import ROBOT_RADIUS, WHEEL_SEPARATION
from vunet_gym.envs.kinematics import WHEEL_ACCEL, BoxContacts, KinematicTurtlebot
from vunet_gym.envs.world_env import PedestriansEnv, StaticEnv

PERIOD, SUBSTEPS = 1 / 3, 80


def _box(x, y, hx, hy, yaw=0.0, z0=0.0, z1=0.7):
    return Box((x, y, (z0 + z1) / 2), (hx, hy, (z1 - z0) / 2), yaw, 0, "test")


def test_gaps_of_a_rotated_box_are_euclidean():
    contacts = BoxContacts([_box(0.0, 0.0, 0.5, 0.1, yaw=np.pi / 2)])  # long along y
    pts = np.array([[1.0, 0.0], [0.0, 1.0], [0.4, 0.8], [0.0, 0.0]])
    gaps = contacts.gaps(pts, 0.0)[:, 0]
    np.testing.assert_allclose(gaps, [0.9, 0.5, np.hypot(0.3, 0.3), -0.1], atol=1e-12)


def test_boxes_above_or_below_the_body_are_no_obstacles():
    top = _box(1.0, 0.0, 0.4, 0.4, z0=0.68, z1=0.72)  # a table top
    seat = _box(1.0, 0.0, 0.2, 0.2, z0=0.425, z1=0.475)  # a chair seat: above the 0.42 m body
    leg = _box(1.0, 0.3, 0.025, 0.025, z0=0.0, z1=0.72)
    assert len(BoxContacts([top, seat]).centers) == 0
    assert len(BoxContacts([top, seat, leg]).centers) == 1


def test_a_thin_leg_is_never_passed_through_at_full_speed():
    leg = _box(0.60, 0.0, 0.025, 0.025)
    robot = KinematicTurtlebot(BoxContacts([leg]), PERIOD, SUBSTEPS)
    robot.set_twist(0.5, 0.0)
    hits = [robot.advance() for _ in range(6)]
    assert hits.index(True) > 0
    x = robot.pose()[0]
    assert 0.60 - 0.025 - ROBOT_RADIUS - 0.01 < x <= 0.60 - 0.025 - ROBOT_RADIUS  # stopped at it
    assert robot.state()[1].tolist() == [0.0, 0.0]  # wheels at rest after the contact


def test_the_wheels_ramp_at_the_acceleration_limit():
    robot = KinematicTurtlebot(BoxContacts([]), PERIOD, SUBSTEPS)
    robot.set_twist(0.5, 0.0)
    assert not robot.advance()
    ramp = 0.5 / WHEEL_ACCEL  # seconds to full speed
    expected = 0.5 * PERIOD - 0.5 * ramp * 0.5
    assert robot.pose()[0] == pytest.approx(expected, abs=2e-3)
    robot.set_twist(0.0, 0.0)  # brake: drives on 0.5^2 / (2 a) metres
    robot.advance()
    assert robot.pose()[0] == pytest.approx(expected + 0.25 / (2 * WHEEL_ACCEL), abs=2e-3)
    robot.set_twist(0.0, 1.0)  # turn on the spot: full rate once the wheels have ramped
    robot.advance()
    yaw = robot.pose()[2]
    robot.advance()
    assert robot.state()[1] == pytest.approx([-WHEEL_SEPARATION / 2, WHEEL_SEPARATION / 2])
    assert robot.pose()[2] - yaw == pytest.approx(PERIOD, abs=1e-9)


def test_kinematic_periods_agree_with_the_dynamic_reference():
    from vunet_gym.bench.physics import physics_agreement

    r = physics_agreement(buildings=3, steps=40, first_building=500, progress=False)
    assert r["periods"] > 150
    assert r["period_agreement"] >= 0.99
    assert r["collisions_kinematic_only"] == 0
    assert r["pose_error_p99_m"] < 0.02 and r["pose_error_max_m"] < 0.05


def test_pictures_do_not_depend_on_the_physics():
    envs = [PedestriansEnv(buildings=[3], floor_labels=True, physics=name)
            for name in ("kinematic", "dynamic")]
    try:
        out = [env.reset(seed=7) for env in envs]
        np.testing.assert_array_equal(out[0][0]["image"], out[1][0]["image"])
        np.testing.assert_array_equal(out[0][1]["floor"], out[1][1]["floor"])
        np.testing.assert_array_equal(out[0][1]["people"], out[1][1]["people"])
        pose = envs[0].pose + [0.05, 0.0, 0.3]
        obs = [env.place_robot(*pose)[0]["image"] for env in envs]
        np.testing.assert_array_equal(obs[0], obs[1])
    finally:
        for env in envs:
            env.close()


def test_unknown_physics_is_refused():
    with pytest.raises(ValueError, match="physics must be one of"):
        StaticEnv(physics="bullet")


def test_a_step_renders_each_needed_face_once(monkeypatch):
    """One atlas render per step: the previous image is the last step's, never re-rendered, and
    the floor label comes from the same face renders."""
    import pybullet

    env = PedestriansEnv(buildings=[3], floor_labels=True)
    try:
        env.reset(seed=1)
        faces = len(env.camera._plan(("fisheye", "fisheye_range"))[0].renders)
        calls = []
        real = pybullet.getCameraImage
        monkeypatch.setattr(pybullet, "getCameraImage", lambda *a, **k: calls.append(1) or
                            real(*a, **k))
        before = env._frame["fisheye"]
        obs, *_ = env.step(np.array([0.2, 0.0], np.float32))
        assert len(calls) == faces <= 5  # no back face: the 190-degree lens never samples it
        np.testing.assert_array_equal(obs["prev_image"], before)
    finally:
        env.close()


def test_bench_world_times_both_physics_in_one_run():
    from vunet_gym.bench.world import bench_world, format_bench_world
    from vunet_gym.models.cpu import cpu_model

    r = bench_world(frames=3, people=2)
    assert r["physics_speedup"] == pytest.approx(r["steps_per_s"] / r["dynamic_steps_per_s"])
    text = format_bench_world(r)
    assert cpu_model() in text and "kinematic" in text and "dynamic" in text
