"""Generate a small synthetic GO-Stanford-style data set, then read it back.

The same as ``vunet-gym generate gs2 --out DIR --episodes 4 --steps 20``: each episode is one
HDF5 file of camera frames (uint8 (T, 128, 128, 3)), the commanded and measured twists, poses,
per-frame traversability and per-pixel drivable-floor labels; ``DIR/manifest.json`` lists them.
Episodes are split into train / val / test by building, never by frame. A rerun resumes.

    python examples/generate_data.py --out out/example_data
    python examples/generate_data.py --out /tmp/d --episodes 2 --steps 5
"""

from __future__ import annotations

import argparse

import numpy as np

from vunet_gym.datasets import WindowDataset, episode_files, load_episode
from vunet_gym.datasets.generate import GenConfig, generate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="out/example_data")
    parser.add_argument("--kind", default="gs2", help="gs2, gs3, gs3-moving, ped, close, doorway")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--steps", type=int, default=20, help="frames per episode (1/3 s each)")
    args = parser.parse_args()

    # only the training buildings' episodes: the default pool of 40 buildings, split 70/15/15
    summary = generate(GenConfig(kind=args.kind, out=args.out, episodes=args.episodes,
                                 steps=args.steps), workers=1, progress=False,
                       splits=("train",))
    print(f"generated {summary['generated']} episode(s) ({summary['frames_generated']} frames), "
          f"skipped {summary['skipped']} already there; {summary['total_episodes']} in the "
          f"manifest")

    files = episode_files(args.out, args.kind, "train")
    episode = load_episode(files[0])
    print(f"{files[0]}: " + ", ".join(f"{k} {v.shape} {v.dtype}" for k, v in episode.items()))
    print(f"traversable frames: {np.mean(episode['traversable']):.0%}, drivable floor: "
          f"{np.mean(episode['floor']):.0%} of the pixels")

    # PyTorch: windows of 3 consecutive frames (images float (3, 3, 128, 128) in [-1, 1])
    windows = WindowDataset(args.out, args.kind, "train", length=3)
    item = windows[0]
    print(f"WindowDataset: {len(windows)} windows; item " +
          ", ".join(f"{k} {tuple(v.shape)}" for k, v in item.items()))


if __name__ == "__main__":
    main()
