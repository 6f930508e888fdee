"""FloorNet (the dense drivable-floor estimator) and the footprint geometry: API contract, bad
inputs, the swept footprint against the camera model, and the training recipe end to end."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym import FloorNet
from vunet_gym.envs.constants import CAMERA_HEIGHT, CONTROL_PERIOD, ROBOT_RADIUS
from vunet_gym.envs.lens import project_fisheye
from vunet_gym.models.footprint import (
    LOOKAHEAD,
    footprint_scores,
    pose_after,
    swept_masks,
    warp_floor_map,
)
from vunet_gym.shields import VUNetShield
from vunet_gym.shields.floor_scores import map_probabilities

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def pixel(x: float, y: float) -> tuple[int, int]:
    """(row, col) of the lens pixel seeing the floor point (x forward, y left) metres."""
    u, v = project_fisheye(np.array([x, y, -CAMERA_HEIGHT]))
    return int(round(v)), int(round(u))


def test_floor_probabilities_contract_and_bad_inputs():
    torch.manual_seed(0)
    net = FloorNet(width=4, precision="fp32")
    frames = np.random.default_rng(0).integers(0, 256, (3, 128, 128, 3), dtype=np.uint8)
    p = net.floor(frames)
    assert p.shape == (3, 128, 128) and p.dtype == np.float32
    assert ((p >= 0) & (p <= 1)).all()
    np.testing.assert_allclose(net.floor(frames[1]), p[1:2], atol=1e-6)  # one frame = a batch
    floats = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 128 - 1.0
    np.testing.assert_allclose(net.floor(floats.numpy()), p, atol=1e-5)
    for bad, match in ((frames[:, :64], "shape"), (frames.astype(np.float32), "shape"),
                       (np.zeros((0, 128, 128, 3), np.uint8), "empty"), ([1, 2], "must be")):
        with pytest.raises(ValueError, match=match):
            net.floor(bad)


def test_a_floor_marker_ahead_lands_in_the_swept_footprint():
    """Straight at 0.5 m/s: the disc covers 0.167 m + LOOKAHEAD of new floor; a marker 0.25 m
    ahead of the centre is inside, one 0.6 m ahead and one 0.35 m to the side are not, and the
    floor under the robot now is excluded."""
    straight, left, spot = swept_masks(np.array([[0.5, 0.0], [0.5, 1.0], [0.0, 1.0]]))
    reach = 0.5 * CONTROL_PERIOD + LOOKAHEAD + ROBOT_RADIUS
    assert straight[pixel(0.25, 0.0)] and straight[pixel(reach - 0.04, 0.0)]
    assert not straight[pixel(reach + 0.05, 0.0)] and not straight[pixel(0.6, 0.0)]
    assert not straight[pixel(0.2, 0.35)] and not straight[pixel(0.1, 0.0)]
    assert straight[pixel(0.2, 0.15)] and straight[pixel(0.2, -0.15)]  # the disc's width
    assert left[pixel(0.2, 0.12)].item() and left.sum() > 0  # a left turn sweeps the left
    assert left[:, :64].sum() > left[:, 64:].sum()  # image left = the robot's left
    assert not spot.any()  # turning on the spot sweeps no new floor


def test_footprint_scores_ignore_what_lies_beside_the_path():
    masks = swept_masks(np.array([[0.5, 0.0], [0.0, 0.5]]))
    floor = np.ones((128, 128), np.float32)
    r, c = pixel(0.25, 0.45)  # an obstacle beside the path
    floor[r - 3:r + 4, c - 3:c + 4] = 0.0
    scores = footprint_scores(np.stack([floor, floor])[:, None], masks)
    assert scores.shape == (2, 1) and scores[0, 0] == 1.0 and scores[1, 0] == 1.0
    r, c = pixel(0.25, 0.0)  # the same obstacle on the path
    floor[r - 3:r + 4, c - 3:c + 4] = 0.0
    assert footprint_scores(floor[None, None], masks[:1])[0, 0] == 0.0


class MovingVUNet:
    """VUNet's ``move_maps`` stand-in: the current map moved unchanged, but all floor gone from
    the views of straight rows; ``predict`` must not be called."""

    image_size = 128

    def __init__(self) -> None:
        self.moved: list[tuple[np.ndarray, np.ndarray]] = []

    def predict(self, *args):
        raise AssertionError("maps='grid' segments no predicted frame")

    def move_maps(self, prev, cur, prev_twist, twists, prev_map, cur_map):
        out = np.repeat(np.repeat(cur_map[None, None], twists.shape[0], 0), twists.shape[1], 1)
        out[np.abs(twists[:, 0, 1]) < 1e-6] = 0.0
        self.moved.append((cur_map, out))
        return out


class Predicting(MovingVUNet):
    """VUNet's ``predict`` stand-in for ``maps="frames"``: black frames."""

    def predict(self, prev, cur, prev_twist, twists):
        return np.zeros((*twists.shape[:2], *cur.shape), np.uint8)


class CountingFloorNet:
    """A one-frame FloorNet stand-in: all floor; records the batch sizes it is called with."""

    image_size = 128

    def __init__(self) -> None:
        self.batches: list[int] = []

    def floor(self, images):
        self.batches.append(len(images))
        return np.ones(images.shape[:3], np.float32)


def test_the_vunet_shield_moves_the_real_frames_maps_along_the_grids():
    """The default ``maps="grid"``: FloorNet sees real frames only, one at a time, each once,
    and the moved maps are scored on each row's footprint: the straight rows' lost floor makes
    the straight proposal unsafe, and multi-path steers. ``maps="frames"`` segments the
    predicted frames instead."""
    vunet, floornet = MovingVUNet(), CountingFloorNet()
    shield = VUNetShield(gym.make("vunet_gym/Static-v0", buildings=[3]), vunet=vunet,
                         floornet=floornet, lazy_paths=False)
    assert shield.maps == "grid"
    floornet.batches.clear()  # the construction's check of the predictors on a blank frame
    shield.reset(seed=0)
    verdict = shield.assess(np.array([0.5, 0.0], np.float32))
    for _ in range(2):
        verdict = shield.apply(verdict)[4]["shield"]
        verdict = shield.assess(np.array([0.5, 0.0], np.float32))
    assert set(floornet.batches) == {1} and len(floornet.batches) <= 3  # one per real frame
    cur_map, moved = vunet.moved[-1]
    assert cur_map.shape == (128, 128)
    twists = np.repeat(verdict["twists"][:, None], shield.horizon, axis=1)
    np.testing.assert_allclose(verdict["probabilities"][:, 1:],
                               map_probabilities(moved, twists), atol=1e-6)
    assert verdict["probabilities"][0, 1] == 0.0 and verdict["source"] in ("L", "R")
    frames = VUNetShield(gym.make("vunet_gym/Static-v0", buildings=[3]), vunet=Predicting(),
                         floornet=floornet, maps="frames", lazy_paths=False)
    frames.reset(seed=0)
    floornet.batches.clear()
    rows = len(frames.assess(np.array([0.5, 0.0], np.float32))["rows"])
    assert floornet.batches == [1, rows * frames.horizon]  # the real frame, then the predictions
    frames.close()
    with pytest.raises(ValueError, match="maps must be one of"):
        VUNetShield(gym.make("vunet_gym/Static-v0", buildings=[3]), vunet=vunet,
                    floornet=floornet, maps="warp")
    with pytest.raises(ValueError, match="maps of shape"):
        map_probabilities(moved[:, :2], twists)
    shield.close()


def test_warping_the_floor_map_follows_the_robot():
    """A marker 1.0 m ahead is 0.5 m ahead after driving 0.5 m straight."""
    floor = np.zeros((128, 128), np.float32)
    r, c = pixel(1.0, 0.0)
    floor[r - 1:r + 2, c - 1:c + 2] = 1.0
    pose = pose_after(np.array([0.5, 0.0]), 3)
    np.testing.assert_allclose(pose, [0.5, 0.0, 0.0])
    warped = warp_floor_map(floor, pose[None])[0]
    assert warped[pixel(0.5, 0.0)] > 0.5 and warped[pixel(1.0, 0.0)] < 0.5


def _linear_fit_accuracy(points: torch.Tensor, labels: torch.Tensor) -> float:
    """Share of ``labels`` (n,) bool that a logistic-regression line through ``points`` (n, 2)
    gets right (1.0 when a straight line separates them)."""
    x = torch.cat([points, torch.ones(len(points), 1)], 1)
    y = labels.float()
    w = torch.zeros(3, requires_grad=True)
    opt = torch.optim.LBFGS([w], max_iter=100)

    def loss() -> torch.Tensor:
        opt.zero_grad()
        out = torch.nn.functional.binary_cross_entropy_with_logits(x @ w, y)
        out.backward()
        return out

    opt.step(loss)
    return float((((x @ w) > 0) == labels).float().mean())


def test_a_floor_transplant_pastes_another_frames_floor_on_one_side_of_a_ground_line():
    from vunet_gym.models.footprint import floor_points
    from vunet_gym.training.floor_transplant import ERODE_PX, transplant_floor

    points, down = floor_points(128)
    ground = torch.from_numpy(points).float()
    n = 6
    images = torch.arange(n, dtype=torch.float32)[:, None, None, None].expand(n, 3, 128, 128)
    floor = torch.from_numpy(down)[None].repeat(n, 1, 1)
    floor[0, 70:90, 50:80] = False  # a box on frame 0's floor
    gen = torch.Generator().manual_seed(0)
    out = transplant_floor(images, floor, ground, gen, 1.0)
    assert torch.equal(transplant_floor(images, floor, ground, gen, 0.0), images)
    changed = (out != images)[:, 0]
    assert changed.any()
    for i in range(n):
        moved = changed[i]
        if not moved.any():
            continue
        assert len(out[i, 0][moved].unique()) == 1  # one donor
        donor = int(out[i, 0][moved][0])
        assert (moved & ~(floor[i] & floor[donor])).sum() == 0  # floor in both frames only
        rows, cols = moved.nonzero().T
        near_box = (rows >= 70 - ERODE_PX) & (rows < 90 + ERODE_PX) & \
            (cols >= 50 - ERODE_PX) & (cols < 80 + ERODE_PX)
        assert not near_box.any() or 0 not in (i, donor)  # kept off the box's edge
        # one side of a straight ground line: a linear classifier of the ground points within
        # 3 m separates the moved pixels from the kept ones (the erosion's rims left out)
        both = (floor[i] & floor[donor]).float()[None, None]
        inner = (1 - torch.nn.functional.max_pool2d(1 - both, 2 * ERODE_PX + 1, 1,
                                                    ERODE_PX))[0, 0] > 0.5
        inner &= ground.norm(dim=-1) < 3.0
        assert _linear_fit_accuracy(ground[inner], moved[inner]) > 0.99
    with pytest.raises(ValueError, match="probability"):
        transplant_floor(images, floor, ground, gen, 1.5)
    with pytest.raises(ValueError, match="floor"):
        transplant_floor(images, floor[:, :64], ground, gen, 0.5)
    with pytest.raises(ValueError, match="twist"):
        transplant_floor(images.repeat(1, 2, 1, 1), floor, ground, gen, 0.5)


def test_a_two_frame_transplant_moves_the_pasted_floor_with_the_robot():
    from vunet_gym.models.footprint import floor_points
    from vunet_gym.training.floor_transplant import transplant_floor

    points, down = floor_points(128)
    ground = torch.from_numpy(points).float()
    n, v = 8, 0.5
    # a ruler on the floor: each current frame's value is 100 * its index + the ground x (m)
    # its pixel sees; the previous frames are -1
    ruler = torch.where(torch.from_numpy(down), ground[..., 0], torch.zeros(()))
    current = (100.0 * torch.arange(n)[:, None, None] + ruler)[:, None].expand(n, 3, 128, 128)
    images = torch.cat([torch.full_like(current, -1.0), current], 1)
    floor = torch.from_numpy(down)[None].repeat(n, 1, 1)
    twist = torch.tensor([[v, 0.0]]).repeat(n, 1)
    out = transplant_floor(images, floor, ground, torch.Generator().manual_seed(3), 1.0, twist)
    previous = out[:, 0]
    pasted = (previous != -1.0) & (ground.norm(dim=-1) < 2.0)
    assert pasted.sum() > 1000
    # the donor's floor point a previous-frame pixel shows is its own, moved by v * dt
    offset = previous - 100.0 * torch.round(previous / 100.0)
    expected = ground[..., 0] - v * CONTROL_PERIOD
    assert (offset - expected)[pasted].abs().max() < 0.05
    still = transplant_floor(images, floor, ground, torch.Generator().manual_seed(3), 1.0,
                             torch.zeros(n, 2))
    pasted = still[:, 0] != -1.0  # standing still: the same floor, at the same pixels
    assert pasted.any() and not (pasted & ~floor).any()
    torch.testing.assert_close(still[:, 0][pasted], still[:, 3][pasted], atol=1e-3, rtol=0)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory) -> str:
    from vunet_gym.datasets.generate import GenConfig, generate

    data = str(tmp_path_factory.mktemp("floor") / "data")
    for kind in ("gs2", "gs3", "gs3-moving", "ped"):
        generate(GenConfig(kind, data, episodes=7, steps=8, buildings=7, seed=2),
                 progress=False, splits=("train", "val"))
    return data


def test_train_floornet_recipe_on_generated_data(tiny_data, tmp_path):
    from vunet_gym.training.recipes import train_model

    card = train_model("floornet", tiny_data, runs=str(tmp_path / "runs"), width=4, epochs=1,
                       batch_size=8, max_steps_per_epoch=2, lr=1e-3, progress=False)
    assert card["weights"].endswith("runs/weights/floornet.safetensors")
    assert card["vunet"]["file"] == "vunet.safetensors"  # the shipped VUNet's predictions
    assert card["hyper"]["transplant"] == 0.0  # the shipped weights' recipe
    assert 0.0 <= card["training"]["floornet"]["best_val"] <= 1.0
    p = FloorNet.from_pretrained(card["weights"]).floor(np.zeros((1, 128, 128, 3), np.uint8))
    assert p.shape == (1, 128, 128)


def test_train_future_floornet_recipe_on_generated_data(tiny_data, tmp_path):
    from vunet_gym.training.recipes import train_model

    card = train_model("floornet-future", tiny_data, runs=str(tmp_path / "runs"), width=4,
                       epochs=1, batch_size=8, max_steps_per_epoch=2, lr=1e-3, transplant=0.5,
                       edge_weight=4.0, edges="people", full_res=True, footprint_weight=1.0,
                       progress=False)
    assert card["hyper"]["transplant"] == 0.5 and card["hyper"]["footprint_weight"] == 1.0
    assert card["hyper"]["edge_weight"] == 4.0 and card["hyper"]["edges"] == "people"
    assert card["weights"].endswith("runs/weights/floornet-future.safetensors")
    assert card["data"]["kinds"] == ["gs2", "gs3", "gs3-moving", "ped"]
    assert 0.0 <= card["training"]["floornet"]["best_val"] <= 1.0
    net = FloorNet.from_pretrained(card["weights"])
    assert net.model.config["full_res"] and net.model.full is not None  # the card's architecture
    frame = np.zeros((128, 128, 3), np.uint8)
    assert net.future(frame, frame, np.zeros(2)).shape == (1, 5, 128, 128)


def test_a_people_head_reads_floor_under_a_person_as_blocked(tiny_data, tmp_path):
    import torch

    from vunet_gym.models.floornet import FloorNetModel
    from vunet_gym.training.recipes import train_model

    model = FloorNetModel(4, 128, frames=2, steps=5, people=True).eval()
    x, twist = torch.randn(2, 6, 128, 128), torch.zeros(2, 2)
    floor, person = model.parts(x, twist)
    assert floor.shape == person.shape == (2, 5, 128, 128)
    free = torch.sigmoid(model(x, twist))  # floor, and no person's disc there
    assert torch.allclose(free, torch.sigmoid(floor) * torch.sigmoid(-person), atol=1e-5)
    assert FloorNetModel(4, 128, frames=2, steps=5).parts(x, twist)[1] is None

    card = train_model("floornet-future", tiny_data, runs=str(tmp_path / "runs"), width=4,
                       epochs=1, batch_size=8, max_steps_per_epoch=2, lr=1e-3, people_head=True,
                       progress=False)
    net = FloorNet.from_pretrained(card["weights"])
    assert net.model.config["people"] and net.model.people  # the card's architecture
    frame = np.zeros((128, 128, 3), np.uint8)
    assert net.future(frame, frame, np.zeros(2)).shape == (1, 5, 128, 128)
    with pytest.raises(ValueError, match="people_head applies to floornet-future"):
        train_model("floornet", tiny_data, runs=str(tmp_path / "runs"), people_head=True)
    with pytest.raises(ValueError, match="extra_kinds applies to floornet-future"):
        train_model("floornet", tiny_data, runs=str(tmp_path / "runs"), extra_kinds=("ped",))


def test_fine_tuning_adds_a_people_head_that_starts_as_the_source_floor_maps(tiny_data, tmp_path):
    import torch

    from vunet_gym.models.floornet import FloorNetModel
    from vunet_gym.training.recipes import train_model

    source = FloorNetModel(4, 128, frames=2, steps=5).eval()
    model = FloorNetModel(4, 128, frames=2, steps=5, people=True).eval()
    model.start_from(source)
    x, twist = torch.randn(2, 6, 128, 128), torch.zeros(2, 2)
    floor, person = model.parts(x, twist)
    assert torch.equal(floor, source.parts(x, twist)[0])
    assert (torch.sigmoid(person) < 0.01).all()  # no person anywhere yet
    with pytest.raises(ValueError, match="only a people head or the alignment may be added"):
        FloorNetModel(8, 128, frames=2, steps=5).start_from(source)  # another width
    with pytest.raises(ValueError, match="only a people head or the alignment may be added"):
        source.start_from(model)  # a head cannot be dropped

    runs = tmp_path / "runs"
    base = train_model("floornet-future", tiny_data, runs=str(runs), width=4, epochs=1,
                       batch_size=8, max_steps_per_epoch=1, progress=False)
    card = train_model("floornet-future", tiny_data, runs=str(runs / "tuned"), width=4,
                       epochs=1, batch_size=8, max_steps_per_epoch=2, lr=1e-3,
                       people_head=True, init_from=base["weights"], progress=False)
    assert card["init_from"]["file"] == "floornet-future.safetensors"
    tuned = FloorNet.from_pretrained(card["weights"]).model
    start = FloorNet.from_pretrained(base["weights"]).model
    assert tuned.people
    moved = [(tuned.state_dict()[k] - v).abs().max() for k, v in start.state_dict().items()
             if k.startswith("down.0.0")]
    assert 0 < max(moved) < 0.01  # two Adam steps from the source's weights, not afresh
    with pytest.raises(ValueError, match="init_from applies to floornet-future"):
        train_model("floornet", tiny_data, runs=str(runs), init_from=base["weights"])
    with pytest.raises(FileNotFoundError, match="init_from: no weights file"):
        train_model("floornet-future", tiny_data, runs=str(runs / "x"),
                    init_from=tmp_path / "missing.safetensors")


def test_people_discs_from_the_stored_positions_are_never_floor_in_the_label(tiny_data):
    from vunet_gym.datasets.readers import episode_files, load_episode, person_discs

    inside = floor_inside = 0
    for path in episode_files(tiny_data, "ped", "train"):
        ep = load_episode(path)
        assert ep["people"].ndim == 3 and ep["people"].shape[0] == len(ep["images"])
        for t in range(len(ep["images"])):
            disc = person_discs(ep["pose"], ep["people"], t, 1)[0]
            inside += int(disc.sum())
            floor_inside += int((disc & ep["floor"][t]).sum())
    assert inside > 0 and floor_inside == 0
    static = load_episode(episode_files(tiny_data, "gs2", "train")[0])
    assert static["people"].shape[1:] == (0, 2)
    assert not person_discs(static["pose"], static["people"], 0, 3).any()


def test_label_edges_mark_the_band_where_floor_meets_not_floor():
    from vunet_gym.training.loops import label_edges

    floor = torch.zeros(1, 1, 8, 8)
    floor[..., 4:] = 1  # floor on the right half
    valid = torch.ones(1, 1, 8, 8, dtype=torch.bool)
    valid[..., 0, :] = False  # an unlabelled row: no edge there
    edges = label_edges(floor, valid, px=1)[0, 0]
    assert not edges[0].any()
    assert edges[1:, 3:5].all() and edges.sum() == 14  # columns 3 and 4 of rows 1-7
    uniform = label_edges(torch.ones(1, 1, 8, 8), valid, px=2)
    assert not uniform.any()  # all floor: no edge
    person = torch.zeros(1, 1, 8, 8, dtype=torch.bool)
    person[..., 6:, 3] = True  # a person's disc in the not-floor half, rows 6-7
    at_person = label_edges(floor, valid, px=1, around=person)[0, 0]
    assert at_person[5:, 3:5].all() and at_person.sum() == 6  # only rows 5-7 of the edge


def test_footprint_loss_charges_the_lowest_pixel_of_each_footprint():
    from vunet_gym.training.loops import footprint_loss

    masks = torch.zeros(2, 1, 6, dtype=torch.bool)
    masks[0, 0, :3] = True  # footprint 0: pixels 0-2
    masks[1, 0, 2:5] = True  # footprint 1: pixels 2-4; pixel 5 is in neither
    floor = torch.ones(1, 1, 6)
    valid = torch.ones(1, 1, 6, dtype=torch.bool)
    sure = torch.full((1, 1, 6), 8.0)
    base = footprint_loss(sure, floor, valid, masks).item()
    assert base < 1e-3
    beside = sure.clone()
    beside[..., 5] = -8.0  # a false obstacle outside every footprint costs nothing
    assert footprint_loss(beside, floor, valid, masks).item() == pytest.approx(base)
    one = sure.clone()
    one[..., 0] = -8.0  # one low pixel in a free footprint costs that footprint's whole loss
    assert footprint_loss(one, floor, valid, masks).item() == pytest.approx(8.0 / 2, abs=1e-2)
    wall = floor.clone()
    wall[..., 4] = 0.0  # an obstacle in footprint 1 read as floor: a miss, as costly
    assert footprint_loss(sure, wall, valid, masks).item() == pytest.approx(8.0 / 2, abs=1e-2)
    unseen = valid.clone()
    unseen[..., 2:5] = False  # footprint 1 has no labelled pixel: left out
    assert footprint_loss(sure, wall, unseen, masks).item() == pytest.approx(base, abs=1e-3)
    logits = one.clone().requires_grad_()
    footprint_loss(logits, floor, valid, masks).backward()
    grad = logits.grad[0, 0]
    assert grad[0] != 0 and grad[1] == 0 and grad[5] == 0  # only footprints' lowest pixels


def test_floornet_training_options_are_refused_for_other_nets_and_bad_values(tmp_path):
    from vunet_gym.training.recipes import train_model

    for option in ({"edge_weight": 2.0}, {"full_res": True}, {"footprint_weight": 1.0}):
        name = next(iter(option))
        with pytest.raises(ValueError, match=f"{name} applies to floornet"):
            train_model("snet", str(tmp_path), runs=str(tmp_path / "runs"), **option)
    with pytest.raises(ValueError, match="footprint_weight must be >= 0"):
        train_model("floornet-future", str(tmp_path), runs=str(tmp_path / "runs"),
                    footprint_weight=-1.0)
    with pytest.raises(ValueError, match="edge_weight must be >= 0"):
        train_model("floornet", str(tmp_path), runs=str(tmp_path / "runs"), edge_weight=-1.0)
    with pytest.raises(ValueError, match="edges must be one of"):
        train_model("floornet-future", str(tmp_path), runs=str(tmp_path / "runs"),
                    edge_weight=2.0, edges="walls")
    with pytest.raises(ValueError, match="edges='people' applies to floornet-future"):
        train_model("floornet", str(tmp_path), runs=str(tmp_path / "runs"), edge_weight=2.0,
                    edges="people")
    with pytest.raises(ValueError, match="edges='people' applies to floornet-future"):
        train_model("floornet-future", str(tmp_path), runs=str(tmp_path / "runs"),
                    edges="people")


def test_training_on_people_discs_refuses_files_without_positions(tmp_path):
    import h5py

    from vunet_gym.datasets.generate import GenConfig, generate
    from vunet_gym.datasets.readers import FutureFloor, episode_files

    data = str(tmp_path / "data")
    generate(GenConfig("ped", data, episodes=3, steps=4, buildings=7, seed=2), progress=False,
             splits=("train",))
    path = episode_files(data, "ped", "train")[0]
    with h5py.File(path, "a") as f:
        del f["people"]  # a file from before the people's positions were stored
    with pytest.raises(OSError, match="no people's positions: regenerate"):
        FutureFloor.from_episodes(data, "ped", "train", 5, people=True)
    assert "person" not in FutureFloor.from_episodes(data, "ped", "train", 5)[0]


def test_aggregation_trains_on_the_frames_the_shield_got_wrong(tiny_data, tmp_path):
    """A barely trained net behind the floor shield is often wrong against the oracle; the
    ``onpolicy`` episodes it drives record those frames, and training with ``aggregate`` adds
    exactly them to the training windows: false stops ``aggregate_repeat`` times, misses
    ``miss_repeat`` times."""
    from vunet_gym.datasets.generate import GenConfig, generate
    from vunet_gym.datasets.readers import FutureFloor, episode_files, load_episode
    from vunet_gym.training.recipes import train_model

    runs = tmp_path / "runs"
    base = train_model("floornet-future", tiny_data, runs=str(runs), width=4, epochs=1,
                       batch_size=8, max_steps_per_epoch=1, progress=False)
    rollouts = str(tmp_path / "round1")
    generate(GenConfig("onpolicy", rollouts, episodes=3, steps=10, buildings=7, seed=2,
                       shield_weights=base["weights"]), progress=False, splits=("train",))
    eps = [load_episode(p) for p in episode_files(rollouts, "onpolicy", "train")]
    misses = sum(int(ep["miss"][1:].sum()) for ep in eps)
    stops = sum(int((ep["false_stop"][1:] & ~ep["miss"][1:]).sum()) for ep in eps)
    assert stops + misses > 0
    for wrong, n in (("any", stops + misses), ("miss", misses), ("false_stop", stops)):
        assert len(FutureFloor.from_episodes(rollouts, "onpolicy", "train", 5,
                                             wrong=wrong)) == n
    plain = train_model("floornet-future", tiny_data, runs=str(runs / "plain"), width=4,
                        epochs=1, batch_size=8, max_steps_per_epoch=1, progress=False)
    card = train_model("floornet-future", tiny_data, runs=str(runs / "agg"), width=4, epochs=1,
                       batch_size=8, max_steps_per_epoch=1, aggregate=(rollouts,),
                       aggregate_repeat=3, miss_repeat=5, init_from=base["weights"],
                       progress=False)
    agg = card["aggregate"]
    assert (agg["false_stops"], agg["misses"], agg["repeat"], agg["miss_repeat"]) == \
        ([stops], [misses], 3, 5)
    assert card["data"]["train_windows"] == plain["data"]["train_windows"] + 3 * stops + 5 * misses
    with pytest.raises(OSError, match="holds no shield verdicts"):
        FutureFloor.from_episodes(tiny_data, "gs2", "train", 5, wrong="any")
    with pytest.raises(ValueError, match="wrong must be None or one of"):
        FutureFloor.from_episodes(rollouts, "onpolicy", "train", 5, wrong="stops")
    with pytest.raises(ValueError, match="aggregate applies to floornet-future"):
        train_model("floornet", tiny_data, runs=str(runs), aggregate=(rollouts,))
