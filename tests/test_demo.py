"""``vunet-gym demo``: a few shielded steps write every output, and the summary adds up."""

import re

import imageio.v3 as iio
import numpy as np
import pytest

from vunet_gym.apps.demo import (
    DEMO_BUILDING,
    DEMO_GOAL_DISTANCE,
    DEMO_SEED,
    Commuter,
    make_teleop,
    shield_state,
)
from vunet_gym.cli.main import main
from vunet_gym.envs.world_env import CrossingEnv
from vunet_gym.media import write_gif

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # 2 threads on busy cores: far slower


def _verdict(intervened: bool, stop: bool, alarm: bool, source: str) -> dict:
    return {"intervened": intervened, "stop": stop, "alarm": alarm, "source": source}


def test_shield_state_names_what_the_shield_did():
    paths = ("LL", "L", "C", "R", "RR")
    assert shield_state(_verdict(False, False, False, "proposed"), paths) == "ok"
    assert shield_state(_verdict(False, False, True, "proposed"), paths) == "ALARM"
    assert shield_state(_verdict(True, False, True, "LL"), paths) == "steer LL"
    assert shield_state(_verdict(True, False, True, "slow 1/2"), paths) == "slow 1/2"
    assert shield_state(_verdict(True, False, True, "creep"), paths) == "creep"
    assert shield_state(_verdict(True, True, True, "stop"), paths) == "STOP"
    # the driver already proposed [0, omega]: the stop changes nothing, so it is an alarm
    assert shield_state(_verdict(False, True, True, "stop"), paths) == "ALARM"


def test_write_gif_round_trips_frames(tmp_path):
    frames = [np.full((8, 12, 3), 40 * k, np.uint8) for k in range(4)]
    path = write_gif(str(tmp_path / "a.gif"), frames, fps=3.0)
    back = iio.imread(path, index=None)
    assert back.shape == (4, 8, 12, 3)
    assert np.abs(back.astype(int) - np.stack(frames)).max() <= 1  # grey levels survive
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif"]  # no temp file left
    with pytest.raises(ValueError, match="at least one frame"):
        write_gif(str(tmp_path / "b.gif"), [])


def test_demo_driver_alone_collides_early():
    """Without a shield the demo's reckless driver hits something within 7 s (21 periods)."""
    env = CrossingEnv(buildings=[DEMO_BUILDING], goal_distance=DEMO_GOAL_DISTANCE)
    try:
        env.reset(seed=DEMO_SEED)
        driver = make_teleop("reckless", DEMO_SEED)
        for _ in range(21):
            _, _, terminated, _, info = env.step(driver(env))
            if terminated:
                break
        assert info["collision"]
    finally:
        env.close()


def test_commuter_heads_for_the_goal():
    """The commuter, unshielded, drives the demo scene to its goal without a collision."""
    env = CrossingEnv(buildings=[DEMO_BUILDING], goal_distance=DEMO_GOAL_DISTANCE)
    try:
        env.reset(seed=DEMO_SEED)
        driver = Commuter(DEMO_SEED)
        for _ in range(90):
            _, _, terminated, _, info = env.step(driver(env))
            if terminated:
                break
        assert info["success"] and not info["collision"]
    finally:
        env.close()


def test_demo_writes_its_outputs_and_counts_add_up(tmp_path, capsys):
    steps = 4
    assert main(["demo", "--out", str(tmp_path), "--steps", str(steps)]) == 0
    out = capsys.readouterr().out
    for name in ("demo.mp4", "demo.gif", "fig7.png", "views.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert iio.imread(tmp_path / "demo.gif", index=None).shape[0] == steps
    summary = out.splitlines()[0]
    m = re.search(r"(\d+) periods \(([\d.]+) s\).*: (\d+) steer\(s\) \+ (\d+) slow\(s\) \+ "
                  r"(\d+) stop\(s\) = "
                  r"(\d+) intervention\(s\), (\d+) alarm\(s\), (\d+) collision\(s\), "
                  r"(\d+) fall\(s\), (\d+) goal\(s\) reached, ([\d.]+) m driven", summary)
    assert m, summary
    (periods, seconds, steers, slows, stops, interventions, alarms, collisions, falls, goals,
     metres) = (float(g) for g in m.groups())
    assert periods == steps and seconds == pytest.approx(steps / 3, abs=0.05)
    assert steers + slows + stops == interventions
    assert alarms >= interventions  # multi-path only changes a command it flagged
    assert collisions + falls + goals <= 1  # one episode, ended by at most one of them
    assert 0.0 <= metres <= steps * 0.5 / 3 + 0.05  # at most v_max for every period
