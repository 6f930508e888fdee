"""Files: one atomic-write helper used everywhere, safe under concurrent writers and crashes;
a per-user cache whose files are verified before use."""

import os
import re
import stat
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from vunet_gym import files
from vunet_gym.envs import humanoid, textures
from vunet_gym.media import write_png

ROOT = Path(__file__).resolve().parent.parent


def test_one_helper_writes_every_file():
    """Only vunet_gym/files.py renames a temp file into place (there were ~10 copies, some
    with fixed temp names)."""
    offenders = []
    for folder in ("vunet_gym", "envs", "shields"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.name == "files.py":
                continue
            text = path.read_text()
            if re.search(r"os\.replace|os\.rename|mkstemp|\.tmp\b", text):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path):
    path = tmp_path / "a.json"
    files.write_json(path, {"v": 1})
    with pytest.raises(RuntimeError), files.atomic_open(path) as f:
        f.write("half")
        raise RuntimeError("killed")
    assert path.read_text() == '{\n "v": 1\n}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_concurrent_writers_of_one_file_never_collide(tmp_path):
    """16 threads write the same PNG at once: each write succeeds and the file is one whole
    image (with a fixed temp name, one writer's rename found its temp file gone)."""
    path = tmp_path / "img.png"
    images = [np.full((32, 32, 3), i * 15, np.uint8) for i in range(16)]
    errors: list[BaseException] = []
    start = threading.Barrier(len(images))

    def write(image: np.ndarray) -> None:
        start.wait()
        try:
            for _ in range(5):
                write_png(str(path), image)
        except BaseException as err:  # noqa: BLE001  (collected and asserted below)
            errors.append(err)

    threads = [threading.Thread(target=write, args=(im,)) for im in images]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    got = cv2.imread(str(path))
    assert any(np.array_equal(got, im) for im in images)
    assert [p.name for p in tmp_path.iterdir()] == ["img.png"]


def test_stale_temps_are_recognised_and_removed(tmp_path):
    with files.atomic_path(tmp_path / "ep.h5") as tmp:
        assert files.is_temp(tmp.name) and tmp.suffix == ".h5"
        tmp.write_bytes(b"x")
        (tmp_path / tmp.name.replace(".h5", "-copy.h5")).write_bytes(b"y")
    (tmp_path / "stale.tmp").write_bytes(b"z")  # not a temp name of ours: kept
    (tmp_path / ".old.1a2b.tmp.h5").write_bytes(b"w")
    assert files.remove_stale_temps(tmp_path) == 1
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".ep")) == [
        "ep.h5", "stale.tmp"]


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    root = tmp_path / "cache"
    monkeypatch.setenv("VUNET_GYM_CACHE", str(root))
    return root


def test_cache_is_per_user_and_private(cache, tmp_path, monkeypatch):
    folder = files.cache_dir("textures")
    assert folder == cache / "textures" and stat.S_IMODE(cache.stat().st_mode) == 0o700
    monkeypatch.delenv("VUNET_GYM_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert files.cache_dir() == tmp_path / "xdg" / "vunet-gym"
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("VUNET_GYM_CACHE", str(shared))
    with pytest.raises(PermissionError, match="writable by others"):
        files.cache_dir()


def test_unwritable_cache_fails_loudly(tmp_path, monkeypatch):
    if os.geteuid() == 0:
        blocker = tmp_path / "file"  # root writes anywhere: a file where a folder must go
        blocker.write_text("")
        monkeypatch.setenv("VUNET_GYM_CACHE", str(blocker / "cache"))
    else:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        monkeypatch.setenv("VUNET_GYM_CACHE", str(locked / "cache"))
    with pytest.raises(OSError, match="cannot create the vunet-gym cache"):
        humanoid._urdf_path()


def test_a_tampered_texture_is_redrawn(cache):
    material = textures.Material("brick", (0.6, 0.3, 0.2), 7)
    path = Path(textures.texture_file(material))
    assert path.parent == cache / "textures"
    expected = path.read_bytes()
    cv2.imwrite(str(path), np.zeros((64, 64, 3), np.uint8))  # a swapped, valid PNG
    assert Path(textures.texture_file(material)).read_bytes() == expected
    path.write_bytes(b"not a png")
    assert Path(textures.texture_file(material)).read_bytes() == expected


def test_a_tampered_humanoid_urdf_is_rewritten(cache):
    path = Path(humanoid._urdf_path())
    assert path.parent == cache
    good = path.read_bytes()
    assert b'<axis xyz="0 0 1"/>' in good
    path.write_bytes(b"<robot name='evil'/>")
    assert Path(humanoid._urdf_path()).read_bytes() == good
