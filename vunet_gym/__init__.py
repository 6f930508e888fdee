"""vunet-gym: simulated camera-only safety for mobile robots.

Importing the package registers the Gymnasium environments (``vunet_gym/Static-v0``,
``vunet_gym/Pedestrians-v0``, ``vunet_gym/Crossing-v0``) without importing pybullet or torch;
``from vunet_gym import VUNet, GONet, FloorNet`` gives the learned models
(:mod:`vunet_gym.models.pretrained`).

Layout, in pipeline order: ``envs`` (the pybullet world), ``datasets`` (generation, splits,
readers), ``models`` (nets, warping, pretrained weights), ``training``, ``evaluation``,
``shields``, ``bench``, ``apps`` (demo, teleop) and ``cli``; ``files`` (atomic writes, cache),
``media`` (PNG / MP4 / GIF) and ``provenance`` serve them all.
"""

from vunet_gym.envs.registration import register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["FloorNet", "GONet", "VUNet", "register_envs"]


def __getattr__(name: str):
    """``VUNet``, ``GONet`` and ``FloorNet`` load torch only when first asked for."""
    if name in ("VUNet", "GONet", "FloorNet"):
        from vunet_gym.models import pretrained as api

        return getattr(api, name)
    raise AttributeError(f"module 'vunet_gym' has no attribute {name!r}")
