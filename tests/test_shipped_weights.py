"""The shipped VUNet and GONet weights on a small fixed set of rendered frames: golden numbers.

Three scenes of four 128 px fisheye frames each (two static buildings, one crossing scene), made
here from fixed seeds and fixed commands, with the 240 Hz dynamic physics they were recorded
with (the kinematic default moves the robot a few millimetres differently). Each test first
checks the frames are the recorded ones, so a failure says whether the world or the models
changed.

Golden numbers recorded on an AMD EPYC (AVX2, no AVX-512/AMX; torch 2.13.0+cpu). Measured spreads
over the 6 predicted frames and 12 + 6 GONet scores:
- fp32 against fp32 (second load, 1 vs 2 threads): bit-identical (spread 0).
- bf16 (forced) against fp32: p on real frames 0.0055, p on predictions 0.0227, predicted-image
  mean 0.175 uint8 levels, L1 to the real frame 0.00085, float image |diff| 0.0078 mean per
  frame and 0.374 max per pixel ([-1, 1] units).
The fp32 tolerances sit far above the measured fp32 spread (0), leaving room for other CPUs'
kernels (not measured), and 5-23x below the bf16 spread; a different weights file or image
scaling moves the numbers by 0.4-0.5 and fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from vunet_gym import GONet, VUNet
from vunet_gym.envs.constants import ROBOT_RADIUS
from vunet_gym.envs.world_env import CrossingEnv, StaticEnv
from vunet_gym.evaluation.metrics import l1
from vunet_gym.models.images import to_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# commands [v m/s, omega rad/s]; ACTIONS[t] takes frame t to frame t + 1
ACTIONS = np.array([[0.3, 0.0], [0.3, 0.3], [0.2, -0.3]], np.float32)
# (env, building, reset seed, facing the outer wall x = 0 from 1 m)
SCENES = [(StaticEnv, 1, 0, False), (CrossingEnv, 2, 0, False), (StaticEnv, 3, 0, True)]

# per scene: mean uint8 level of frames 0..3; measured twist at frame 1 (prev_twist)
FRAME_MEANS = [[94.585917, 95.095093, 95.227478, 95.250529],
               [108.951558, 108.949687, 109.500814, 108.855998],
               [100.763855, 100.780396, 100.860982, 100.385315]]
PREV_TWISTS = [[0.2669005, 0.0013448], [0.2684336, 0.0012983], [0.2702664, -0.0000663]]
# fp32 goldens per scene: frames 2, 3 predicted from frames 0, 1 (two-step rollout)
PRED_MEANS = [[96.394511, 96.615092], [110.005514, 110.063171], [101.717875, 101.269958]]
PRED_L1 = [[0.016010, 0.016047], [0.023698, 0.027585], [0.008234, 0.010405]]
P_REAL = [[0.809118, 0.818664, 0.901892, 0.867199], [0.922414, 0.965505, 0.943328, 0.944010],
          [0.795962, 0.817947, 0.428746, 0.300177]]
P_PRED = [[0.882354, 0.847639], [0.943106, 0.941913], [0.443028, 0.370273]]

FRAME_TOL = 0.01  # uint8 levels; rendering is deterministic (spread 0)
TWIST_TOL = 1e-5  # m/s, rad/s; the goldens are rounded to 1e-7
MEAN_TOL = 0.02  # uint8 levels (bf16 moved it 0.175)
L1_TOL = 1e-4  # [0, 1] units (bf16 moved it 0.00085)
P_TOL = 1e-3  # probability (bf16 moved it 0.023)
# bf16 against fp32 bounds: about twice the measured spread (see the module docstring)
# measured 0.0055 and 0.0227; the README's latency section reports at most 0.112 over its decisions
BF16_P_MAX = {"p_real": 0.012, "p_pred": 0.05}
BF16_IMAGE_MEAN = 0.015  # [-1, 1] units per frame, measured 0.0078
BF16_IMAGE_MAX = 0.75  # [-1, 1] units, one pixel, measured 0.374 (sharp edges)


def _scene(cls, building: int, seed: int, wall: bool) -> tuple[np.ndarray, np.ndarray]:
    """Frames (4, 128, 128, 3) uint8 and measured twists (4, 2) under ACTIONS."""
    env = cls(buildings=[building], physics="dynamic")
    try:
        obs, _ = env.reset(seed=seed)
        if wall:  # the clearest row 1 m from the outer wall, facing it
            row = int(np.argmax(env.plan.clearance[:, 20]))
            obs, _ = env.place_robot(ROBOT_RADIUS + 1.0, row * 0.05 + 0.025, np.pi)
        images, twists = [obs["image"]], [obs["twist"]]
        for action in ACTIONS:
            obs, *_ = env.step(action)
            images.append(obs["image"])
            twists.append(obs["twist"])
        return np.stack(images), np.stack(twists)
    finally:
        env.close()


@pytest.fixture(scope="module")
def frames() -> list[tuple[np.ndarray, np.ndarray]]:
    return [_scene(*s) for s in SCENES]


def _outputs(frames, precision: str) -> list[dict[str, np.ndarray]]:
    vunet = VUNet.from_pretrained(precision=precision)
    gonet = GONet.from_pretrained(precision=precision)
    out = []
    for images, twists in frames:
        pred = vunet.predict(images[0], images[1], twists[1], ACTIONS[None, 1:])[0]
        pred_float = vunet.predict(to_model(images[0])[0], to_model(images[1])[0], twists[1],
                                   ACTIONS[None, 1:])[0]
        out.append({"mean": pred.mean(axis=(1, 2, 3)), "l1": l1(pred, images[2:]),
                    "p_real": gonet.traversability(images), "p_pred": gonet.traversability(pred),
                    "float": pred_float.numpy()})
    return out


@pytest.fixture(scope="module")
def fp32(frames) -> list[dict[str, np.ndarray]]:
    return _outputs(frames, "fp32")


def _check_frames(frames) -> None:
    means = [images.mean(axis=(1, 2, 3)) for images, _ in frames]
    np.testing.assert_allclose(means, FRAME_MEANS, atol=FRAME_TOL, rtol=0,
                               err_msg="the rendered world changed, not the models")
    np.testing.assert_allclose([tw[1] for _, tw in frames], PREV_TWISTS, atol=TWIST_TOL, rtol=0,
                               err_msg="the robot's motion changed, not the models")


def test_rendered_frames_are_the_recorded_ones(frames):
    _check_frames(frames)
    assert all(images.shape == (4, 128, 128, 3) and images.dtype == np.uint8
               for images, _ in frames)


def test_shipped_weights_give_the_golden_numbers(frames, fp32):
    _check_frames(frames)
    for name, golden, tol in (("mean", PRED_MEANS, MEAN_TOL), ("l1", PRED_L1, L1_TOL),
                              ("p_real", P_REAL, P_TOL), ("p_pred", P_PRED, P_TOL)):
        got = np.array([row[name] for row in fp32])
        np.testing.assert_allclose(got, golden, atol=tol, rtol=0, err_msg=name)


def test_bf16_stays_close_to_fp32_on_real_frames(frames, fp32):
    _check_frames(frames)
    bf16 = _outputs(frames, "bf16")
    for key in ("p_real", "p_pred"):
        diff = max(np.abs(a[key] - b[key]).max() for a, b in zip(bf16, fp32, strict=True))
        assert diff < BF16_P_MAX[key], (key, diff)
    image = [np.abs(a["float"] - b["float"]) for a, b in zip(bf16, fp32, strict=True)]
    assert max(d.mean(axis=(1, 2, 3)).max() for d in image) < BF16_IMAGE_MEAN
    assert max(d.max() for d in image) < BF16_IMAGE_MAX
