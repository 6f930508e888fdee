"""The package's shape: what importing costs, which way dependencies point, the env ids'
registration, and the public imports the README shows."""

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _fresh(code: str) -> str:
    """Run ``code`` in a fresh interpreter; its stdout."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_gym_make_with_the_module_prefix_needs_no_import():
    out = _fresh("import gymnasium as gym\n"
                 "env = gym.make('vunet_gym:vunet_gym/Static-v0')\n"
                 "print(type(env.unwrapped).__name__); env.close()")
    assert out.endswith("StaticEnv")


def test_no_dead_gymnasium_plugin_entry_point():
    """Gymnasium 1.x loads no ``gymnasium.envs`` plugins: such an entry point does nothing."""
    eps = importlib.metadata.entry_points(group="gymnasium.envs")
    assert not [ep for ep in eps if ep.value.startswith("vunet_gym")]
    assert "gymnasium.envs" not in (ROOT / "pyproject.toml").read_text()


@pytest.mark.parametrize("module, absent", [
    ("vunet_gym", ("pybullet", "torch")),
    ("vunet_gym.shields.decision", ("pybullet", "torch")),
    ("vunet_gym.envs.constants", ("pybullet", "torch")),
    ("vunet_gym.datasets.splits", ("pybullet", "torch")),
    ("vunet_gym.models.pretrained", ("pybullet",)),
    ("vunet_gym.envs.world_env", ("torch",)),
])
def test_importing_loads_only_what_a_module_needs(module, absent):
    out = _fresh(f"import sys, {module}\nprint([m for m in {absent!r} if m in sys.modules])")
    assert out == "[]"


def test_dependencies_point_one_way():
    """envs/ needs no torch; the models need no pybullet."""
    def imports(folder: str, name: str) -> list[str]:
        pattern = re.compile(rf"^\s*(import|from) {name}\b", re.M)
        return [str(p.relative_to(ROOT)) for p in (ROOT / folder).rglob("*.py")
                if pattern.search(p.read_text())]

    assert imports("envs", "torch") == []
    assert imports("vunet_gym/models", "pybullet") == []


def test_the_readmes_imports_work():
    _fresh("from vunet_gym import VUNet, GONet\n"
           "from vunet_gym.shields import VUNetShield, DepthShield, OracleShield, make_shield\n"
           "from vunet_gym.datasets import WindowDataset, FrameDataset, balanced_frames, "
           "GoStanfordDataset\n"
           "from vunet_gym.envs.world_env import default_config\n"
           "from vunet_gym.envs.camera import Camera\n"
           "import vunet_gym.envs.registration as r; assert len(r.ENV_IDS) == 3")
