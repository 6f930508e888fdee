"""Data-set generation: files, determinism, resume after SIGKILL, splits, readers."""

import json
import os
import signal
import subprocess
import sys
import time

import cv2
import h5py
import numpy as np
import pytest

from vunet_gym.datasets.generate import GenConfig, generate, read_episode_attrs
from vunet_gym.datasets.readers import (
    FrameDataset,
    GoStanfordDataset,
    WindowDataset,
    balanced_frames,
    load_episode,
)
from vunet_gym.datasets.splits import building_splits


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("data"))
    generate(GenConfig("gs2", out, episodes=3, steps=8, buildings=4), progress=False)
    generate(GenConfig("gs3", out, episodes=2, steps=6, buildings=4), progress=False)
    return out


def test_episode_files_follow_the_format(tiny):
    manifest = json.load(open(os.path.join(tiny, "manifest.json")))
    assert len(manifest["episodes"]) == 5
    with h5py.File(os.path.join(tiny, "gs2", "gs2_00000.h5")) as f:
        t = f["images"].shape[0]
        assert f["images"].shape == (t, 128, 128, 3) and f["images"].dtype == np.uint8
        assert f["images"].compression == "gzip"
        for key, shape in (("twist", (t, 2)), ("odom_twist", (t, 2)), ("pose", (t, 3))):
            assert f[key].shape == shape
        for key in ("traversable", "collision", "fall"):
            assert f[key].shape == (t,) and f[key].dtype == bool
        assert set(f.attrs) >= {"building", "split", "kind", "dt"}
        assert f.attrs["kind"] == "gs2" and abs(f.attrs["dt"] - 1 / 3) < 1e-9
    gs3 = load_episode(os.path.join(tiny, "gs3", "gs3_00000.h5"))
    assert np.all(gs3["twist"] == 0) and np.ptp(gs3["pose"], axis=0).max() < 0.01


def test_same_command_byte_identical_images(tiny, tmp_path):
    generate(GenConfig("gs2", str(tmp_path), episodes=1, steps=8, buildings=4), progress=False)
    a = load_episode(os.path.join(tiny, "gs2", "gs2_00000.h5"))
    b = load_episode(os.path.join(str(tmp_path), "gs2", "gs2_00000.h5"))
    assert a["images"].tobytes() == b["images"].tobytes()
    np.testing.assert_array_equal(a["twist"], b["twist"])


def test_close_calls_are_the_shielded_reckless_drivers_frames(tmp_path):
    """The reckless driver proposes full speed or turns on the spot; in the ``close`` kind the
    floor shield slows it near walls, so slowed commands are recorded, close to an obstacle."""
    generate(GenConfig("close", str(tmp_path), episodes=1, steps=30, buildings=4),
             progress=False)
    ep = load_episode(os.path.join(str(tmp_path), "close", "close_00000.h5"))
    v = ep["twist"][:, 0]
    assert np.any((v > 0.05) & (v < 0.45))  # slowed by the shield
    assert ep["free_distance"].min() < 0.5 and ep["floor"].any()
    with h5py.File(os.path.join(str(tmp_path), "close", "close_00000.h5")) as f:
        assert f.attrs["kind"] == "close"


def test_doorway_episodes_drive_through_a_door_onto_another_floor(tmp_path):
    """Each ``doorway`` episode starts before a door and crosses into a room whose floor is of
    another material, through the gap (the straight segment clears every wall), and most end
    at their goal there (the careful driver detours around furniture in a few)."""
    from vunet_gym.datasets.generate import doorway_crossing
    from vunet_gym.envs.building import generate_building
    from vunet_gym.envs.constants import ROBOT_RADIUS

    plan = generate_building(3)
    start, heading, goal = doorway_crossing(plan, np.random.default_rng(0))
    a, b = plan.room_at(start), plan.room_at(goal)
    assert a >= 0 and b >= 0 and a != b
    assert plan.rooms[a].floor_material != plan.rooms[b].floor_material
    way = np.array([np.cos(heading), np.sin(heading)])
    assert np.allclose((goal - start) / np.linalg.norm(goal - start), way)
    line = start + np.linspace(0, 1, 100)[:, None] * (goal - start)
    assert plan.free_clearance(line).min() >= ROBOT_RADIUS + 0.05

    steps = 40
    generate(GenConfig("doorway", str(tmp_path), episodes=3, steps=steps, buildings=4),
             progress=False)
    files = sorted((tmp_path / "doorway").glob("*.h5"))
    assert files
    at_goal = 0
    for path in files:
        ep = load_episode(str(path))
        plan = generate_building(int(read_episode_attrs(str(path))["building"]))
        rooms = [plan.room_at(xy) for xy in ep["pose"][:, :2]]
        assert rooms[-1] != rooms[0] >= 0, path.name  # through the door
        assert plan.rooms[rooms[-1]].floor_material != plan.rooms[rooms[0]].floor_material
        assert not ep["collision"].any()
        at_goal += len(ep["images"]) < steps
    assert at_goal >= 1


def test_splits_are_by_building_disjoint_and_reproducible():
    s = building_splits(3, 40)
    assert s == building_splits(3, 40)
    counts = {k: sum(v == k for v in s.values()) for k in ("train", "val", "test")}
    assert counts == {"train": 28, "val": 6, "test": 6}


def test_the_physics_is_a_run_setting_and_unrecorded_files_are_dynamic(tmp_path):
    out = str(tmp_path)
    generate(GenConfig("gs3", out, episodes=1, steps=3, buildings=4, physics="dynamic"),
             progress=False)
    path = os.path.join(out, "gs3", "gs3_00000.h5")
    assert read_episode_attrs(path)["physics"] == "dynamic"
    with pytest.raises(ValueError, match="physics dynamic there, kinematic now"):
        generate(GenConfig("gs3", out, episodes=1, steps=3, buildings=4), progress=False)
    with h5py.File(path, "a") as f:  # a file from before the physics was recorded
        del f.attrs["physics"]
    assert read_episode_attrs(path)["physics"] == "dynamic"
    s = generate(GenConfig("gs3", out, episodes=1, steps=3, buildings=4, physics="dynamic"),
                 progress=False)
    assert s["skipped"] == 1


def test_varied_looks_change_the_pictures_not_the_labels(tmp_path):
    out = str(tmp_path)
    for looks, folder in (("default", "a"), ("varied", "b")):
        generate(GenConfig("gs2", os.path.join(out, folder), episodes=1, steps=4, buildings=4,
                           looks=looks), progress=False)
    a, b = (os.path.join(out, f, "gs2", "gs2_00000.h5") for f in "ab")
    assert read_episode_attrs(b)["looks"] == "varied"
    with h5py.File(a) as fa, h5py.File(b) as fb:
        assert np.array_equal(fa["floor"][:], fb["floor"][:])
        assert np.array_equal(fa["pose"][:], fb["pose"][:])
        assert np.abs(fa["images"][:].astype(int) - fb["images"][:]).mean() > 10
    with pytest.raises(ValueError, match="looks default there, varied now"):
        generate(GenConfig("gs2", os.path.join(out, "a"), episodes=1, steps=4, buildings=4,
                           looks="varied"), progress=False)


def test_the_closed_loop_pools_run_seeds_make_no_data(tmp_path):
    for seed, pool in ((45, "evaluation pool"), (46, "tuning pool")):
        with pytest.raises(ValueError, match=pool):
            generate(GenConfig("gs3", str(tmp_path), episodes=1, steps=3, seed=seed),
                     progress=False)


def test_runs_of_two_seeds_share_a_directory(tmp_path):
    out = str(tmp_path)
    for seed in (0, 1):
        generate(GenConfig("gs3", out, episodes=1, steps=3, seed=seed, buildings=4),
                 progress=False)
    manifest = json.load(open(os.path.join(out, "manifest.json")))
    building = {e["file"]: e["building"] for e in manifest["episodes"]}
    assert sorted(building) == ["gs3/gs3_00000.h5", "gs3/gs3_s1_00000.h5"]
    assert building["gs3/gs3_00000.h5"] in building_splits(0, 4)  # each run's own pool
    assert building["gs3/gs3_s1_00000.h5"] in building_splits(1, 4)


def test_rerun_skips_finished_and_repairs_corrupt(tiny):
    path = os.path.join(tiny, "gs2", "gs2_00001.h5")
    with open(path, "wb") as f:
        f.write(b"not an hdf5 file")
    with pytest.raises(OSError, match="gs2_00001.h5"):
        load_episode(path)
    s = generate(GenConfig("gs2", tiny, episodes=3, steps=8, buildings=4), progress=False)
    assert s["generated"] == 1 and s["skipped"] == 2
    assert read_episode_attrs(path)["frames"] > 0


def finished(name: str) -> bool:
    """A finished episode file (not a writer's temporary ``.<name>.<random>.tmp.h5``)."""
    return name.endswith(".h5") and not name.startswith(".")


def test_sigkill_mid_run_then_resume(tmp_path):
    out = str(tmp_path)
    cmd = [sys.executable, "-m", "vunet_gym.cli", "generate", "gs2", "--out", out,
           "--episodes", "5", "--steps", "12", "--buildings", "4", "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    folder = os.path.join(out, "gs2")
    deadline = time.time() + 120
    while time.time() < deadline:
        if os.path.isdir(folder) and any(finished(n) for n in os.listdir(folder)):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = [n for n in os.listdir(folder) if finished(n)]
    assert 1 <= len(done) < 5, "the kill should land part-way"
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    names = sorted(os.listdir(folder))
    assert names == [".lock"] + [f"gs2_{i:05d}.h5" for i in range(5)]  # no temporary file left
    for n in names[1:]:
        assert read_episode_attrs(os.path.join(folder, n))["frames"] > 0


def test_window_and_frame_readers(tiny):
    split = read_episode_attrs(os.path.join(tiny, "gs2", "gs2_00000.h5"))["split"]
    win = WindowDataset(tiny, "gs2", split, length=3)
    item = win[0]
    assert item["images"].shape == (3, 3, 128, 128)
    assert item["images"].min() >= -1 and item["images"].max() <= 1
    assert item["twists"].shape == (3, 2) and item["traversable"].shape == (3,)
    frames = FrameDataset.from_episodes(tiny, ["gs2", "gs3"], split)
    assert frames[0]["image"].shape == (3, 128, 128)
    with pytest.raises(ValueError, match="kinds"):
        WindowDataset(tiny, "gs9", split, length=2)
    with pytest.raises(ValueError, match="traversable"):
        balanced_frames(tiny, ["gs2", "gs3"], split, per_class=10_000)


def test_go_stanford_layout(tmp_path):
    rng = np.random.default_rng(0)
    base = tmp_path / "hand_labelled_dataset" / "data_test_annotation"
    for folder, n in (("positive_L", 3), ("negative_L", 2), ("positive_R", 1)):
        (base / folder).mkdir(parents=True)
        for i in range(n):
            img = rng.integers(0, 255, (128, 128, 3), dtype=np.uint8)
            cv2.imwrite(str(base / folder / f"img_build7_{100 + i}_{folder[-1]}.jpg"), img)
    (base / "positive_L" / "notes.txt").write_text("ignored")
    ds = GoStanfordDataset(str(tmp_path), "test")
    assert len(ds) == 6 and int(ds.labels.sum()) == 4
    assert set(ds.buildings) == {7} and ds[0]["image"].shape == (3, 128, 128)
    assert len(GoStanfordDataset(str(tmp_path), "test", cameras=("L",))) == 5
    with pytest.raises(FileNotFoundError, match="data_train_annotation"):
        GoStanfordDataset(str(tmp_path), "train")


def test_onpolicy_episodes_cycle_drivers_scenarios_and_modes_and_record_verdicts(tmp_path):
    """Episode i of ``onpolicy`` drives its scenario, driver and mode (``episode_setting``)
    through the floor shield and records per frame whether the decision was wrong against the
    oracle; the manifest counts them; a rerun with other shield weights is refused."""
    from vunet_gym.datasets.generate import episode_setting

    assert episode_setting("onpolicy", 0) == ("Static", "careful", "multipath")
    assert episode_setting("onpolicy", 5) == ("Crossing", "noisy", "multipath")
    assert episode_setting("onpolicy", 13) == ("Pedestrians", "careful", "early_warning")
    out = str(tmp_path / "onpolicy")
    generate(GenConfig("onpolicy", out, episodes=2, steps=12, buildings=4), progress=False)
    manifest = json.load(open(os.path.join(out, "manifest.json")))
    for entry in manifest["episodes"]:
        path = os.path.join(out, entry["file"])
        ep = load_episode(path)
        t = len(ep["images"])
        assert ep["false_stop"].shape == ep["miss"].shape == (t,)
        assert ep["false_stop"].dtype == bool and not ep["false_stop"][-1]
        assert entry["false_stops"] == ep["false_stop"].sum()
        assert entry["misses"] == ep["miss"].sum()
        with h5py.File(path) as f:
            assert (f.attrs["scenario"], f.attrs["driver"], f.attrs["mode"]) == \
                episode_setting("onpolicy", int(f.attrs["index"]))
            assert f.attrs["shield"] == entry["shield"] and len(entry["shield"]) == 12
    other = tmp_path / "other.safetensors"
    other.write_bytes(b"not the shipped weights")
    with pytest.raises(ValueError, match="shield"):
        generate(GenConfig("onpolicy", out, episodes=2, steps=12, buildings=4,
                           shield_weights=str(other)), progress=False)
    with pytest.raises(ValueError, match="shield_weights applies to the shielded kinds"):
        GenConfig("gs2", out, episodes=1, shield_weights=str(other))
    with pytest.raises(FileNotFoundError, match="no weights file"):
        GenConfig("onpolicy", out, episodes=1, shield_weights=str(tmp_path / "missing"))
