"""The walking humanoid: size, feet on the floor, animation, heading, kinematic (no contacts)."""

from __future__ import annotations

import math
import time

import numpy as np
import pybullet as p
import pytest

from vunet_gym.envs.humanoid import PARTS, Humanoid, random_outfit


@pytest.fixture()
def client():
    cid = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    p.createMultiBody(0, plane, physicsClientId=cid)
    yield cid
    p.disconnect(cid)


def body_aabb(cid: int, body: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for link in range(-1, p.getNumJoints(body, physicsClientId=cid)):
        a, b = p.getAABB(body, link, physicsClientId=cid)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return lo, hi


def link_index(cid: int, body: int, name: str) -> int:
    for j in range(p.getNumJoints(body, physicsClientId=cid)):
        if p.getJointInfo(body, j, physicsClientId=cid)[12].decode() == name:
            return j
    raise KeyError(name)


def test_height_and_feet_on_floor(client):
    for height in (1.6, 1.7, 1.8):
        h = Humanoid(client, height=height)
        tops = []
        for phase in np.linspace(0.0, 1.0, 12, endpoint=False):
            h.set_pose(1.0, -2.0, 0.3, phase)
            lo, hi = body_aabb(client, h.body_id)
            assert abs(lo[2]) < 0.01, f"lowest point {lo[2]:.3f} m at phase {phase:.2f}"
            assert 1.55 <= hi[2] - lo[2] <= 1.85
            assert np.linalg.norm((lo[:2] + hi[:2]) / 2 - [1.0, -2.0]) < 0.35  # where it was put
            tops.append(hi[2])
        assert abs(max(tops) - height) < 0.01
        assert 1.2 < h.stride_length < 1.45


def test_phase_moves_the_legs(client):
    h = Humanoid(client)
    right, left = (link_index(client, h.body_id, n) for n in ("right_ankle", "left_ankle"))

    def state(phase: float):
        h.set_pose(0.0, 0.0, 0.0, phase)
        joints = p.getJointStatesMultiDof(h.body_id, h.joint_indices, physicsClientId=client)
        feet = [p.getLinkState(h.body_id, j, physicsClientId=client)[4] for j in (right, left)]
        return [np.array(s[0]) for s in joints], np.array(feet)

    j0, f0 = state(0.0)
    j1, f1 = state(0.5)
    knees = [i for i, q in enumerate(j0) if len(q) == 1]
    assert max(abs(j0[i][0] - j1[i][0]) for i in knees) > 0.1  # knees bend differently
    # half a cycle later the feet have swapped: the front foot is now the back foot
    assert np.sign(f0[0, 0] - f0[1, 0]) != np.sign(f1[0, 0] - f1[1, 0])
    j2, _ = state(1.0)  # phase is taken modulo 1
    assert all(np.allclose(a, b) for a, b in zip(j0, j2, strict=True))


@pytest.mark.parametrize("heading", [0.0, 1.0, math.pi / 2, 2.5, -2.0])
def test_heading_is_respected(client, heading):
    h = Humanoid(client)
    names = ("right_hip", "left_hip", "right_ankle", "left_ankle")
    idx = {n: link_index(client, h.body_id, n) for n in names}
    fwd = np.array([math.cos(heading), math.sin(heading)])
    left = np.array([-math.sin(heading), math.cos(heading)])
    for phase in (0.1, 0.6):
        h.set_pose(3.0, 4.0, heading, phase)
        st = {n: p.getLinkState(h.body_id, j, physicsClientId=client) for n, j in idx.items()}
        hips = np.array(st["left_hip"][4][:2]) - st["right_hip"][4][:2]
        assert hips @ left / np.linalg.norm(hips) > math.cos(math.radians(20))  # left is left
        # the stance (lower) foot is flat: its centre (toes) lies ahead of the ankle joint
        foot = min(("right_ankle", "left_ankle"), key=lambda f: st[f][4][2])
        toe = np.array(st[foot][0][:2]) - st[foot][4][:2]
        assert toe @ fwd / np.linalg.norm(toe) > math.cos(math.radians(25))


def test_people_collide_with_nothing(client):
    h = Humanoid(client)
    h.set_pose(0.0, 0.0, 0.0, 0.25)
    box_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1] * 3, physicsClientId=client)
    falling = p.createMultiBody(1.0, box_shape, basePosition=[0, 0.15, 2.2],
                                physicsClientId=client)
    # a resting "robot" box right inside the person's right leg: it must not be pushed
    robot = p.createMultiBody(2.0, box_shape, basePosition=[0.0, -0.1, 0.1],
                              physicsClientId=client)
    for k in range(240):
        h.set_pose(0.0, 0.0, 0.0, 0.25 + k / 240)
        p.stepSimulation(physicsClientId=client)
        assert not p.getContactPoints(bodyA=h.body_id, physicsClientId=client)
    z = p.getBasePositionAndOrientation(falling, physicsClientId=client)[0][2]
    assert z < 0.15  # fell through the person onto the floor
    pos = p.getBasePositionAndOrientation(robot, physicsClientId=client)[0]
    assert np.allclose(pos[:2], [0.0, -0.1], atol=2e-3)


def test_physics_does_not_move_a_posed_person(client):
    h = Humanoid(client)
    h.set_pose(1.0, 1.0, 0.5, 0.3)
    p.stepSimulation(physicsClientId=client)  # the first step after loading may nudge it
    h.set_pose(1.0, 1.0, 0.5, 0.3)
    n = p.getNumJoints(h.body_id, physicsClientId=client)

    def links():
        return np.array([p.getLinkState(h.body_id, j, physicsClientId=client)[4]
                         for j in range(n)])

    before = links()
    for _ in range(80):  # one control period at 240 Hz
        p.stepSimulation(physicsClientId=client)
    assert np.abs(links() - before).max() < 1e-9


def test_render_follows_pose_and_colours(client):
    outfit = random_outfit(np.random.default_rng(7))
    h = Humanoid(client, rgba=outfit)
    chest = link_index(client, h.body_id, "chest")
    shapes = p.getVisualShapeData(h.body_id, physicsClientId=client)
    chest_rgba = [s[7] for s in shapes if s[1] == chest][0]
    assert np.allclose(chest_rgba, outfit["shirt"], atol=1e-6)
    view = p.computeViewMatrix([3.0, 0.0, 1.0], [0.0, 0.0, 0.9], [0.0, 0.0, 1.0])
    proj = p.computeProjectionMatrixFOV(50, 1.0, 0.1, 10.0)

    def image():
        img = p.getCameraImage(48, 48, view, proj, renderer=p.ER_TINY_RENDERER,
                               physicsClientId=client)[2]
        return np.asarray(img, dtype=np.int16)[..., :3]

    h.set_pose(0.0, 0.0, 0.0, 0.0)
    a = image()
    p.stepSimulation(physicsClientId=client)
    h.set_pose(0.0, 0.0, 0.0, 0.5)
    b = image()
    h.hide()
    empty = image()
    assert np.abs(a - b).mean() > 0.5  # the sleeping body is drawn in its new pose
    assert np.abs(a - empty).mean() > 2.0


def test_outfits_seeded_and_valid():
    a, b = random_outfit(np.random.default_rng(3)), random_outfit(np.random.default_rng(3))
    assert a == b and set(a) == set(PARTS)
    assert all(len(c) == 4 and all(0.0 <= x <= 1.0 for x in c) for c in a.values())
    shirts = {random_outfit(np.random.default_rng(s))["shirt"] for s in range(5)}
    assert len(shirts) == 5


def test_bad_input_and_pose_cost(client):
    with pytest.raises(ValueError, match="height"):
        Humanoid(client, height=float("nan"))
    with pytest.raises(ValueError, match="unknown parts"):
        Humanoid(client, rgba={"hat": (1, 0, 0, 1)})
    h = Humanoid(client)
    with pytest.raises(ValueError, match="finite"):
        h.set_pose(0.0, float("nan"), 0.0, 0.0)
    t = time.perf_counter()
    for k in range(500):
        h.set_pose(0.01 * k, 0.0, 0.1 * k, 0.013 * k)
    per_call = (time.perf_counter() - t) / 500
    assert per_call < 1e-3  # ~0.02-0.05 ms on an idle core; generous for shared CI machines
