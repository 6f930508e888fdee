"""Synthetic GO-Stanford-style data sets: generation (:mod:`.generate`), building splits
(:mod:`.splits`), statistics (:mod:`.stats`) and the PyTorch readers (:mod:`.readers`), whose
names are importable from here (``from vunet_gym.datasets import WindowDataset``; they load
torch on first use)."""

from importlib import import_module
from typing import Any

_READERS = ("FloorFrames", "FrameDataset", "GoStanfordDataset", "WindowDataset", "balanced_frames",
            "balanced_targets", "episode_files", "load_episode")

__all__ = list(_READERS)


def __getattr__(name: str) -> Any:
    if name not in _READERS:
        raise AttributeError(f"module 'vunet_gym.datasets' has no attribute {name!r}")
    return getattr(import_module("vunet_gym.datasets.readers"), name)
