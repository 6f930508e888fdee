"""The built wheel ships what the package needs: built from a copy of the sources, installed
(not editable) into a fresh venv whose only other packages are this interpreter's dependencies,
it imports from that venv's site-packages, has every shipped weights file, draws its textures
into an empty cache, decides with the floor shield, runs the demo and refuses ``train
--publish`` (an installed package is not a source checkout)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("pyproject.toml", "README.md", "vunet_gym", "envs", "shields")  # what the build reads


def _run(cmd: list, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300,
                          **kwargs)
    assert done.returncode == 0, f"{cmd}\n{done.stdout}\n{done.stderr}"
    return done


def _build_wheel(src: Path, dist: Path) -> Path:
    """The wheel of ``src`` in ``dist``: with this interpreter's setuptools where it builds wheels
    itself (>= 70.1), else in pip's isolated build environment (from the package index)."""
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", dist, src]
    try:
        import setuptools

        if tuple(int(x) for x in setuptools.__version__.split(".")[:2]) >= (70, 1):
            cmd.append("--no-build-isolation")
    except ImportError:
        pass
    _run(cmd)
    (wheel,) = dist.glob("vunet_gym-*.whl")
    return wheel


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> dict:
    """A fresh venv with the wheel installed: its python, site-packages and a clean env."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:  # a copy: the build writes build/ and egg-info beside the sources
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy2
        kwargs = {"ignore": shutil.ignore_patterns("__pycache__")} if copy is shutil.copytree \
            else {}
        copy(ROOT / name, src / name, **kwargs)
    wheel = _build_wheel(src, tmp / "dist")
    _run([sys.executable, "-m", "venv", "--without-pip", tmp / "venv"])
    python = tmp / "venv" / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index",
          "-q", wheel])
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
                .stdout.strip())
    # torch, pybullet, ... from this interpreter; a plain path entry, so its .pth files (the
    # editable install's finder among them) are not run
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env |= {"VUNET_GYM_CACHE": str(tmp / "cache"), "OMP_NUM_THREADS": "1"}
    return {"python": python, "bin": tmp / "venv" / "bin", "site": site, "env": env, "tmp": tmp}


def _python(venv: dict, code: str) -> str:
    """stdout of ``code`` in the venv: isolated (-I), from a folder outside the checkout."""
    return _run([venv["python"], "-I", "-c", code], cwd=venv["tmp"], env=venv["env"]).stdout


def test_the_installed_wheel_imports_ships_its_weights_and_decides(venv):
    out = _python(venv, """
import gymnasium as gym, numpy as np
import vunet_gym, vunet_gym.envs, vunet_gym.shields
from vunet_gym import FloorNet, GONet, VUNet
from vunet_gym.provenance import WEIGHTS_DIR, source_checkout
from vunet_gym.shields import make_shield
for module in (vunet_gym, vunet_gym.envs, vunet_gym.shields):
    print("file", module.__file__)
print("weights", *sorted(p.name for p in WEIGHTS_DIR.iterdir()))
print("checkout", source_checkout())
VUNet.from_pretrained(), GONet.from_pretrained(), FloorNet.from_pretrained()
env = make_shield("floor", gym.make("vunet_gym/Static-v0", buildings=[3]))
env.reset(seed=0)
info = env.step(np.array([0.5, 0.0], np.float32))[4]["shield"]
print("decision", info["source"], info["probabilities"].shape, bool(info["scored"][0].all()))
""")
    lines = dict(line.split(" ", 1) for line in out.splitlines() if " " in line)
    files = [line.split(" ", 1)[1] for line in out.splitlines() if line.startswith("file ")]
    assert len(files) == 3 and all(Path(f).is_relative_to(venv["site"]) for f in files), files
    shipped = sorted(p.name for p in (ROOT / "vunet_gym" / "weights").iterdir()
                     if p.suffix in (".safetensors", ".json"))
    assert lines["weights"].split() == shipped
    assert lines["checkout"] == "None"
    assert lines["decision"].endswith("(8, 5) True")
    assert list((Path(venv["env"]["VUNET_GYM_CACHE"]) / "textures").glob("*.png"))


def test_the_installed_cli_runs_the_demo_and_refuses_to_publish(venv):
    demo = venv["tmp"] / "demo"
    _run([venv["bin"] / "vunet-gym", "demo", "--steps", "2", "--out", demo], cwd=venv["tmp"],
         env=venv["env"])
    assert {p.name for p in demo.iterdir()} >= {"demo.gif", "fig7.png", "views.png"}
    refused = subprocess.run([venv["bin"] / "vunet-gym", "train", "snet", "--publish", "--data",
                              venv["tmp"]], cwd=venv["tmp"], env=venv["env"],
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "--weights-dir" in refused.stderr
