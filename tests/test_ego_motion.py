"""The previous frame resampled into the current view: the floor plane's geometry, real frames
from the simulator, and the FloorNet that reads it."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import vunet_gym  # noqa: F401  (registers the ids)
from vunet_gym import FloorNet
from vunet_gym.models.ego_motion import PreviousViewAligner
from vunet_gym.models.floornet import FloorNetModel
from vunet_gym.models.footprint import floor_pixels_from, pose_after
from vunet_gym.models.images import to_float

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("twist", [[0.5, 0.0], [0.5, 0.95], [0.0, -1.0], [0.2, 1e-8]])
def test_floor_pixels_sample_where_the_previous_view_saw_that_floor(twist):
    aligner = PreviousViewAligner(128)
    grid = aligner.grid(torch.tensor([twist]))[0].numpy()  # (2, S, S) in [-1, 1]
    uv = (grid.transpose(1, 2, 0) + 1) / 2 * 127
    expected, down = floor_pixels_from(pose_after(np.array(twist), 1)[None])
    np.testing.assert_allclose(uv[down], expected[0][down], atol=1e-2)
    still = (aligner.grid(torch.zeros(1, 2))[0].numpy().transpose(1, 2, 0) + 1) / 2 * 127
    rows, cols = np.mgrid[:128, :128]
    inside = aligner.lens.numpy()
    np.testing.assert_allclose(still[inside], np.stack([cols, rows], -1)[inside], atol=1e-2)


def test_driving_ahead_the_aligned_previous_frame_matches_the_floor_of_the_current_one():
    env = gym.make("vunet_gym/Static-v0", buildings=[3], image_view="fisheye", image_size=128,
                   floor_labels=True)
    env.reset(seed=1)
    aligner = PreviousViewAligner(128)
    for _ in range(3):
        obs, _, _, _, info = env.step(np.array([0.5, 0.0], np.float32))
    env.close()
    prev, cur = to_float(obs["prev_image"][None]), to_float(obs["image"][None])
    floor = torch.from_numpy(info["floor"])
    aligned = aligner(prev, torch.from_numpy(obs["twist"][None]))
    before = (prev - cur).abs().mean(1)[0][floor].mean()
    after = (aligned - cur).abs().mean(1)[0][floor].mean()
    assert obs["twist"][0] > 0.3 and after < 0.5 * before
    outside = ~aligner.lens
    torch.testing.assert_close(aligned[..., outside], prev[..., outside])


def test_an_aligned_floornet_saves_its_setting_and_starts_from_an_unaligned_one(tmp_path):
    torch.manual_seed(0)
    plain = FloorNetModel(4, 128, frames=2, steps=5)
    model = FloorNetModel(4, 128, frames=2, steps=5, aligned=True)
    model.start_from(plain)
    assert model.config["aligned"] and "aligned" not in plain.config
    assert set(model.state_dict()) == set(plain.state_dict())  # no weights of its own
    frames = np.random.default_rng(0).integers(0, 256, (2, 128, 128, 3), dtype=np.uint8)
    moving = np.array([0.5, 0.5], np.float32)
    path = tmp_path / "aligned.safetensors"
    FloorNet(model, precision="fp32").save_pretrained(path, {"test": True})
    loaded = FloorNet.from_pretrained(path, precision="fp32")
    assert loaded.model.config == model.config
    np.testing.assert_allclose(loaded.future(frames[0], frames[1], moving),
                               FloorNet(model.eval(), precision="fp32").future(
                                   frames[0], frames[1], moving), atol=1e-5)
    plain_maps = FloorNet(plain.eval(), precision="fp32").future(frames[0], frames[1], moving)
    assert not np.allclose(loaded.future(frames[0], frames[1], moving), plain_maps, atol=1e-3)
    with pytest.raises(ValueError, match="aligned needs frames=2"):
        FloorNetModel(4, 128, aligned=True)
