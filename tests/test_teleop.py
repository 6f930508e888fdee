"""``vunet-gym teleop`` without a screen: the keys' commands, the shield it drives under by
default, and one loop step on a real env (pygame is needed only for the window)."""

import numpy as np
import pytest

from vunet_gym.apps import teleop
from vunet_gym.cli.main import build_parser
from vunet_gym.shields import FloorShield
from vunet_gym.shields.base import MAX_REVERSE
from vunet_gym.shields.floor_shield import FLOOR_P_MIN


@pytest.mark.parametrize("keys, expected", [
    ((), [0.0, 0.0]),
    (("up",), [teleop.V_FORWARD, 0.0]),
    (("up", "left"), [teleop.V_FORWARD, teleop.W_TURN]),
    (("down", "right"), [-MAX_REVERSE, -teleop.W_TURN]),
    (("left", "right"), [0.0, 0.0]),
    (("up", "left", "stop"), [0.0, 0.0]),
])
def test_keys_to_commands(keys, expected):
    action = teleop.command(dict.fromkeys(keys, True))
    assert action.dtype == np.float32
    np.testing.assert_allclose(action, expected)


def test_reversing_is_never_faster_than_a_shield_passes():
    """Every shield stops reversing faster than ``max_reverse`` (the camera looks ahead only)."""
    assert teleop.V_REVERSE <= MAX_REVERSE
    assert -teleop.command({"down": True})[0] <= MAX_REVERSE


def test_the_default_is_the_floor_shield_at_its_own_threshold(one_torch_thread):
    args = build_parser().parse_args(["teleop"])
    assert (args.shield, args.mode, args.scenario) == ("floor", "multipath", "Crossing")
    for mode in ("multipath", "early_warning"):
        env = teleop.make_teleop_env("Static", args.shield, mode)
        assert isinstance(env, FloorShield) and env.mode == mode
        assert env.p_min == FLOOR_P_MIN[mode]
        env.close()


def test_a_loop_step_drives_the_shielded_env_and_says_what_happened(one_torch_thread):
    env = teleop.make_teleop_env("Static", "floor", "multipath")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.dtype == np.uint8
    back = teleop.command({"down": True})
    info, line, done = teleop.drive(env, back)
    assert not done and info["shield"]["source"] != "stop"  # the slow reverse passes
    np.testing.assert_array_equal(info["shield"]["executed"], back)
    info, line, _ = teleop.drive(env, teleop.command({"up": True}))
    assert line.startswith(info["shield"]["source"])
    scored = [row for row, s in zip(info["shield"]["rows"], info["shield"]["scored"],
                                    strict=True) if s.all()]
    assert scored and all(f"{row}:" in line for row in scored)
    assert "nan" not in line
    env.close()
    plain = teleop.make_teleop_env("Static", "none", "multipath")
    plain.reset(seed=0)
    info, line, _ = teleop.drive(plain, teleop.command({"up": True}))
    assert "shield" not in info and "STOP" not in line
    plain.close()
