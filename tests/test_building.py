"""Procedural buildings: determinism, variety, connectivity, drop-offs."""

import cv2
import numpy as np
import pytest

from vunet_gym.envs.building import DEFAULT_LIGHT, DROP, FREE, OBSTACLE, generate_building
from vunet_gym.envs.robot import RADIUS


def test_same_seed_same_building():
    a, b = generate_building(7), generate_building(7)
    assert a.boxes == b.boxes and a.drops == b.drops and a.materials == b.materials
    assert np.array_equal(a.grid, b.grid)


def test_seeds_give_varied_buildings():
    plans = [generate_building(s) for s in range(12)]
    sizes = {(p.width, p.depth) for p in plans}
    assert len(sizes) >= 6
    assert all(len(p.rooms) >= 2 for p in plans)
    assert sum(len(p.drops) > 0 for p in plans) >= 4, "drop-offs should be common"
    assert all(sum(b.kind != "wall" for b in p.boxes) > 0 for p in plans), "every plan furnished"
    assert len({p.materials[p.rooms[0].floor_material] for p in plans}) == 12


@pytest.mark.parametrize("seed", range(8))
def test_free_space_is_connected_for_the_robot(seed):
    plan = generate_building(seed)
    drivable = (plan.clearance >= RADIUS).astype(np.uint8)
    n, labels = cv2.connectedComponents(drivable)
    sizes = np.bincount(labels[drivable > 0])
    assert sizes.max() >= 0.9 * drivable.sum(), "most free space is reachable through doorways"


def test_grid_marks_walls_furniture_and_drops():
    plan = next(p for p in map(generate_building, range(20)) if p.drops)
    d = plan.drops[0]
    centre = np.array([[(d.x0 + d.x1) / 2, (d.y0 + d.y1) / 2]])
    assert plan.cell_values(centre)[0] == DROP
    wall = next(b for b in plan.boxes if b.kind == "wall")
    assert plan.cell_values(np.array([wall.center[:2]]))[0] == OBSTACLE
    assert plan.cell_values(np.array([[-1.0, 1.0]]))[0] == OBSTACLE  # outside the building
    rng = np.random.default_rng(0)
    pts = np.array([plan.sample_free(rng, 0.5) for _ in range(50)])
    assert np.all(plan.cell_values(pts) == FREE)
    assert np.all(plan.free_clearance(pts) >= 0.45)


def test_segments_outline_every_box_and_drop():
    plan = generate_building(3)
    seg = plan.segments()
    assert seg.shape == (4 * (len(plan.boxes) + len(plan.drops)), 2, 2)


def test_bad_seed_raises():
    with pytest.raises(ValueError, match="seed"):
        generate_building(-1)


def test_varied_looks_repaint_the_same_building():
    plans = [(generate_building(s), generate_building(s, "varied")) for s in range(10)]
    for plain, varied in plans:
        assert np.array_equal(plain.grid, varied.grid) and plain.drops == varied.drops
        assert [b.center for b in plain.boxes] == [b.center for b in varied.boxes]
        assert varied.light != plain.light == DEFAULT_LIGHT
        assert varied.light.direction[2] > 0, "lit from above"
        for r in varied.rugs:
            assert any(q.x0 <= r.x0 < r.x1 <= q.x1 and q.y0 <= r.y0 < r.y1 <= q.y1
                       for q in varied.rooms), "a rug lies inside one room"
    assert generate_building(4, "default").materials == plans[4][0].materials
    floors = {v.materials[r.floor_material].pattern for _, v in plans for r in v.rooms}
    walls = {v.materials[b.material].pattern for _, v in plans for b in v.boxes
             if b.kind == "wall"}
    assert {"brick", "panels", "concrete"} <= floors, "floors that look like walls"
    assert {"wood", "carpet"} <= walls, "walls that look like floors"
    assert sum(len(v.rugs) > 0 for _, v in plans) >= 3
    one = plans[0][1]
    wall_mats = [b.material for b in one.boxes if b.kind == "wall"]
    assert len(set(wall_mats)) == len(wall_mats), "every wall piece its own material"


def test_unknown_looks_raise():
    with pytest.raises(ValueError, match="looks must be one of"):
        generate_building(1, "shiny")
