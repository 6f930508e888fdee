"""PyTorch readers for the generated data sets and the released GO-Stanford layout.

Items are dicts of tensors. Images are float32 (3, H, W) in [-1, 1] ((x - 128) / 128, as the
authors' code normalises), twists float32 [v m/s, omega rad/s].

- :class:`WindowDataset`: windows of ``length`` consecutive frames of one episode:
  ``images`` (K, 3, H, W), ``twists`` (K, 2) where ``twists[i]`` is the measured twist executed
  from frame i to i + 1, ``commands`` (K, 2) the commanded twists, ``traversable`` (K,) bool.
  SNet trains on K = 2 from moving-robot data, DNet on K = 3 from fixed-robot data, and the
  evaluation uses K = 6 (previous, current and four future frames).
- :class:`FrameDataset`: single frames with their label: ``image`` (3, H, W), ``label`` bool.
- :class:`FloorFrames`: single frames with their drivable-floor label ``floor`` (H, W) bool.
- :class:`FutureFloor`: frame pairs with the floor now and the next periods, in the current view.
- :func:`balanced_frames`: the paper's balanced traversability set (n traversable + n
  untraversable frames just before a collision, fall or person contact) from held-out buildings.
- :class:`GoStanfordDataset`: the released GO-Stanford folders of 128x128 JPEGs.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence

import cv2
import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from vunet_gym.datasets.splits import KINDS, SPLITS
from vunet_gym.envs.crowd import PERSON_RADIUS
from vunet_gym.models.footprint import floor_points, from_frame, relative_pose, warp_floor_map
from vunet_gym.models.images import to_float


def _check_choice(name: str, values: Sequence[str], valid: Sequence[str]) -> list[str]:
    values = [values] if isinstance(values, str) else list(values)
    bad = [v for v in values if v not in valid]
    if bad or not values:
        raise ValueError(f"{name} must be a non-empty subset of {tuple(valid)}, got {values}")
    return values


def episode_files(root: str, kinds: Sequence[str] | str, split: str) -> list[str]:
    """Episode files of ``kinds`` in ``split`` listed by ``root/manifest.json``."""
    kinds = _check_choice("kinds", kinds, KINDS)
    _check_choice("split", split, SPLITS)
    path = os.path.join(root, "manifest.json")
    if not os.path.exists(path):
        raise FileNotFoundError(f"no manifest.json in {root!r}: generate data with "
                                "`vunet-gym generate KIND --out DIR` first")
    with open(path) as f:
        episodes = json.load(f)["episodes"]
    return [os.path.join(root, e["file"]) for e in episodes
            if e["kind"] in kinds and e["split"] == split]


OPTIONAL = ("people", "false_stop", "miss")
"""Per-frame datasets only some episode files hold (``load_episode`` reads them where there)."""


def _frame_count(path: str) -> int:
    """Frames of an episode file, read without loading them; ``OSError`` naming the file."""
    try:
        with h5py.File(path, "r") as f:
            return int(f["images"].shape[0])
    except (OSError, KeyError) as err:
        raise OSError(f"episode file {path} is missing or corrupt: {err}") from err


def load_episode(path: str, depth: bool = False) -> dict[str, np.ndarray]:
    """All arrays of one episode file (``floor`` (T, 128, 128) bool and ``free_distance`` (T,)
    float32 metres among them, and ``people`` (T, n, 2), ``false_stop`` and ``miss`` (T,) bool
    where the file has them); raises
    ``OSError`` naming the file if it is unusable (a file from before the dense labels:
    regenerate it)."""
    keys = ["images", "twist", "odom_twist", "pose", "traversable", "floor", "free_distance",
            "collision", "fall"]
    try:
        with h5py.File(path, "r") as f:
            data = {k: f[k][:] for k in keys + (["depth"] if depth else [])
                    + [k for k in OPTIONAL if k in f]}
    except (OSError, KeyError) as err:
        raise OSError(f"episode file {path} is missing or corrupt: {err}") from err
    n = len(data["images"])
    if data["images"].shape[1:] != (128, 128, 3) or data["images"].dtype != np.uint8:
        raise OSError(f"episode file {path}: images must be (T, 128, 128, 3) uint8, got "
                      f"{data['images'].shape} {data['images'].dtype}")
    if any(len(v) != n for v in data.values()):
        raise OSError(f"episode file {path}: datasets have different frame counts")
    return data


class WindowDataset(Dataset):
    """Windows of ``length`` consecutive frames from the episodes of ``kinds`` in ``split``.

    Windows never cross episodes; ``stride`` spaces their start frames. All images are held in
    memory as uint8 (about 49 kB a frame, 16 kB more for the floor labels). Items also hold
    ``floor`` (K, S, S) bool, the drivable-floor labels, and ``free_distance`` (K,) metres.
    """

    def __init__(self, root: str, kinds: Sequence[str] | str, split: str, length: int,
                 stride: int = 1) -> None:
        if length < 1 or stride < 1:
            raise ValueError(f"length and stride must be >= 1, got {length}, {stride}")
        self.length = length
        self.episodes = [load_episode(p) for p in episode_files(root, kinds, split)]
        self.index = [(e, t) for e, ep in enumerate(self.episodes)
                      for t in range(0, len(ep["images"]) - length + 1, stride)]
        if not self.index:
            raise ValueError(f"no window of {length} frames for kinds {kinds} in split {split!r} "
                             f"under {root!r}")

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, t = self.index[i]
        ep, sl = self.episodes[e], slice(t, t + self.length)
        return {"images": to_float(ep["images"][sl]),
                "twists": torch.from_numpy(ep["odom_twist"][sl].astype(np.float32)),
                "commands": torch.from_numpy(ep["twist"][sl].astype(np.float32)),
                "traversable": torch.from_numpy(ep["traversable"][sl].astype(bool)),
                "floor": torch.from_numpy(ep["floor"][sl].astype(bool)),
                "free_distance": torch.from_numpy(ep["free_distance"][sl].astype(np.float32))}


def _every_frame(root: str, kinds: Sequence[str] | str, split: str, stride: int,
                 label: str) -> tuple[np.ndarray, np.ndarray]:
    """(images, ``label`` array) of every ``stride``-th frame of the episodes of ``kinds`` in
    ``split``, concatenated; ValueError if there are none."""
    eps = [load_episode(p) for p in episode_files(root, kinds, split)]
    if not eps:
        raise ValueError(f"no episodes of {kinds} in split {split!r} under {root!r}")
    return (np.concatenate([e["images"][::stride] for e in eps]),
            np.concatenate([e[label][::stride] for e in eps]))


class FrameDataset(Dataset):
    """Single frames and traversability labels, from ``(image uint8 HxWx3, label)`` arrays."""

    def __init__(self, images: np.ndarray, labels: np.ndarray) -> None:
        if len(images) != len(labels):
            raise ValueError(f"images ({len(images)}) and labels ({len(labels)}) differ in length")
        self.images, self.labels = np.asarray(images, np.uint8), np.asarray(labels, bool)

    @classmethod
    def from_episodes(cls, root: str, kinds: Sequence[str] | str, split: str,
                      stride: int = 1) -> FrameDataset:
        return cls(*_every_frame(root, kinds, split, stride, "traversable"))

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"image": to_float(self.images[i]), "label": torch.tensor(bool(self.labels[i]))}


class FloorFrames(Dataset):
    """Frames with their drivable-floor labels, from ``images`` (N, S, S, 3) uint8 and ``floor``
    (N, S, S) bool arrays: items ``{"image": (3, S, S) in [-1, 1], "floor": (S, S) bool}``."""

    def __init__(self, images: np.ndarray, floor: np.ndarray) -> None:
        if images.shape[:3] != floor.shape:
            raise ValueError(f"images {images.shape} and floor {floor.shape} must share (N, S, S)")
        self.images, self.floor = np.asarray(images, np.uint8), np.asarray(floor, bool)

    @classmethod
    def from_episodes(cls, root: str, kinds: Sequence[str] | str, split: str,
                      stride: int = 1) -> FloorFrames:
        """Every ``stride``-th frame of the episodes of ``kinds`` in ``split``."""
        return cls(*_every_frame(root, kinds, split, stride, "floor"))

    def __len__(self) -> int:
        return len(self.floor)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"image": to_float(self.images[i]), "floor": torch.from_numpy(self.floor[i])}


IGNORE = 255
"""A :class:`FutureFloor` target pixel that carries no label (the future view does not see
that floor, or the episode ends first)."""


def future_floor_targets(floor: np.ndarray, poses: np.ndarray, t: int, steps: int) -> np.ndarray:
    """(steps, S, S) uint8 targets of frame ``t`` of an episode with labels ``floor`` (N, S, S)
    bool and poses (N, 3) [x, y, yaw] (world): target 0 is frame t's label; target k >= 1 is
    frame t + k's label reprojected into frame t's view (the floor seen now, as it will be k
    periods later: 1 drivable, 0 not), ``IGNORE`` where frame t + k does not see it or does not
    exist."""
    out = np.full((steps, *floor.shape[1:]), IGNORE, np.uint8)
    out[0] = floor[t]
    for k in range(1, min(steps, len(floor) - t)):
        view = relative_pose(poses[t + k], poses[t])  # frame t's pose, seen from frame t + k
        warped = warp_floor_map(floor[t + k].astype(np.float32), view[None], unseen=-1.0)[0]
        out[k] = np.where(warped < 0, IGNORE, warped >= 0.5)
    return out


def person_discs(poses: np.ndarray, people: np.ndarray, t: int, steps: int,
                 size: int = 128) -> np.ndarray:
    """(steps, S, S) bool: the floor pixels of frame ``t``'s view whose floor point lies in a
    person's disc (``PERSON_RADIUS``, the label's) k = 0 .. steps - 1 periods later, from an
    episode's ``poses`` (N, 3) [x, y, yaw] and ``people`` (N, n, 2) (world, metres); False
    past the episode's end."""
    points, down = floor_points(size)
    world = np.stack(from_frame(points[down], np.asarray(poses[t], np.float64)), axis=1)  # (M, 2)
    out = np.zeros((steps, size, size), bool)
    for k in range(min(steps, len(people) - t)):
        if len(people[t + k]):
            gap = np.linalg.norm(world[:, None] - people[t + k][None], axis=-1).min(axis=1)
            out[k][down] = gap < PERSON_RADIUS
    return out


class FutureFloor(Dataset):
    """Pairs of frames with the floor maps now and ``steps - 1`` periods ahead, in the current
    view (:func:`future_floor_targets`), for the two-frame FloorNet: items ``{"image": (6, S, S)
    frames t-1, t in [-1, 1], "twist": (2,) measured t-1 -> t, "floor": (steps, S, S) uint8
    (1 floor, 0 not, ``IGNORE`` unlabelled)}``, and with ``people`` also ``"person": (steps, S,
    S) bool`` (:func:`person_discs`)."""

    def __init__(self, images: np.ndarray, twists: np.ndarray, floor: np.ndarray,
                 person: np.ndarray | None = None) -> None:
        if not len(images) == len(twists) == len(floor) or images.shape[1] != 2:
            raise ValueError(f"need images (N, 2, S, S, 3), twists (N, 2), floor (N, K, S, S); "
                             f"got {images.shape}, {twists.shape}, {floor.shape}")
        if person is not None and person.shape != floor.shape:
            raise ValueError(f"person {person.shape} must have floor's shape {floor.shape}")
        self.images, self.twists, self.floor = images, twists.astype(np.float32), floor
        self.person = person

    @classmethod
    def from_episodes(cls, root: str, kinds: Sequence[str] | str, split: str, steps: int,
                      stride: int = 1, people: bool = False,
                      wrong: str | None = None) -> FutureFloor:
        """Every ``stride``-th frame t >= 1 of the episodes of ``kinds`` in ``split``;
        ``people``: with the people's discs (files generated with people's positions);
        ``wrong`` (files of the shielded kinds): only the frames at which the shield was wrong
        against the oracle, every one of them: ``"any"``, ``"miss"`` (``miss``) or
        ``"false_stop"`` (``false_stop`` but not ``miss``, so the two are disjoint)."""
        if wrong not in (None, *WRONG):
            raise ValueError(f"wrong must be None or one of {WRONG}, got {wrong!r}")
        paths = episode_files(root, kinds, split)
        if not paths:
            raise ValueError(f"no episodes of {kinds} in split {split!r} under {root!r}")
        frames = [_wrong_frames(path, wrong) if wrong else range(1, _frame_count(path), stride)
                  for path in paths]
        n, size = sum(map(len, frames)), 128
        images = np.empty((n, 2, size, size, 3), np.uint8)  # filled in place: no second copy
        twists = np.empty((n, 2), np.float32)
        floor = np.empty((n, steps, size, size), np.uint8)
        person = np.empty((n, steps, size, size), bool) if people else None
        i = 0
        for path, times in zip(paths, frames, strict=True):
            if not len(times):  # e.g. an episode without a wrong frame: nothing to load
                continue
            ep = load_episode(path)
            if people and "people" not in ep:
                raise OSError(f"episode file {path} has no people's positions: regenerate the "
                              "data set (vunet-gym generate) to train on people's discs")
            for t in times:
                images[i] = ep["images"][t - 1:t + 1]
                twists[i] = ep["odom_twist"][t - 1]
                floor[i] = future_floor_targets(ep["floor"], ep["pose"], t, steps)
                if people:
                    person[i] = person_discs(ep["pose"], ep["people"], t, steps)
                i += 1
        return cls(images, twists, floor, person)

    def __len__(self) -> int:
        return len(self.floor)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        item = {"image": to_float(self.images[i]).flatten(0, 1),
                "twist": torch.from_numpy(self.twists[i]),
                "floor": torch.from_numpy(self.floor[i])}
        if self.person is not None:
            item["person"] = torch.from_numpy(self.person[i])
        return item


WRONG = ("any", "miss", "false_stop")
"""The wrong frames ``FutureFloor.from_episodes`` can take (its ``wrong``)."""


def _wrong_frames(path: str, wrong: str) -> np.ndarray:
    """Frames t >= 1 of a shielded episode file that are ``wrong`` (one of ``WRONG``);
    ``OSError`` naming the file if it holds no verdicts."""
    try:
        with h5py.File(path, "r") as f:
            false_stop, miss = f["false_stop"][:], f["miss"][:]
    except (OSError, KeyError) as err:
        raise OSError(f"episode file {path} holds no shield verdicts (false_stop, miss): "
                      f"generate it with a shielded kind (onpolicy): {err}") from err
    mask = {"any": false_stop | miss, "miss": miss, "false_stop": false_stop & ~miss}[wrong]
    return np.flatnonzero(mask[1:]) + 1


def balanced_targets(episodes: Sequence[dict[str, np.ndarray]], per_class: int, before: int = 4,
                     min_t: int = 0, seed: int = 0) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Pick ``per_class`` traversable and ``per_class`` untraversable frames, as the paper's
    balanced set: untraversable frames first from the ``before`` frames ending an episode that
    ends in a collision or fall (just before it), then any other frame labelled untraversable
    (people ahead in fixed-robot data); traversable ones uniformly. Frames before ``min_t`` are
    skipped (room for input frames). Returns ((episode, frame) pairs, labels (2 per_class,)).
    Raises ``ValueError`` naming the shortfall."""
    rng = np.random.default_rng(seed)
    pos, near, neg = [], [], []
    for e, ep in enumerate(episodes):
        n = len(ep["images"])
        ended = bool(ep["collision"][-1] or ep["fall"][-1])
        for t in range(min_t, n):
            if ep["traversable"][t]:
                pos.append((e, t))
            else:
                (near if ended and t >= n - before else neg).append((e, t))
    order = [near[i] for i in rng.permutation(len(near))] + \
            [neg[i] for i in rng.permutation(len(neg))]
    if len(pos) < per_class or len(order) < per_class:
        raise ValueError(f"{len(pos)} traversable and {len(order)} untraversable frames "
                         f"available; {per_class} of each needed")
    chosen = [pos[i] for i in rng.choice(len(pos), per_class, replace=False)]
    return chosen + order[:per_class], np.array([True] * per_class + [False] * per_class)


def balanced_frames(root: str, kinds: Sequence[str] | str, split: str = "test",
                    per_class: int = 200, before: int = 4, seed: int = 0) -> FrameDataset:
    """The balanced traversability set (:func:`balanced_targets`) of ``kinds`` in ``split``."""
    episodes = [load_episode(p) for p in episode_files(root, kinds, split)]
    try:
        picks, labels = balanced_targets(episodes, per_class, before, seed=seed)
    except ValueError as err:
        raise ValueError(f"split {split!r} of {kinds}: {err}") from err
    return FrameDataset(np.stack([episodes[e]["images"][t] for e, t in picks]), labels)


_GS_NAME = re.compile(r"img_build(?P<building>\d+)_(?P<frame>\d+)_(?P<cam>[LR])\.jpe?g$", re.I)
_GS_SPLITS = {"train": "train", "val": "vali", "test": "test"}


class GoStanfordDataset(FrameDataset):
    """The released GO-Stanford layout (see reference/original-code.md section 5).

    ``root/hand_labelled_dataset/data_<split>_annotation/{positive,negative}_{L,R}/`` (labelled)
    and ``root/whole_dataset/data_<split>/{positive,unlabel}_{L,R}/`` (``positive`` = traversable
    frames for the GAN, ``unlabel`` = unlabelled, given label False here and meant only for
    unsupervised use). Files are 128x128 JPEGs named ``img_build<X>_<frame>_<L|R>.jpg``.
    ``self.buildings`` and ``self.frames`` hold the ids parsed from the names.
    """

    def __init__(self, root: str, split: str, subset: str = "hand_labelled",
                 cameras: Sequence[str] = ("L", "R")) -> None:
        _check_choice("split", split, SPLITS)
        _check_choice("cameras", cameras, ("L", "R"))
        if subset == "hand_labelled":
            base = os.path.join(root, "hand_labelled_dataset",
                                f"data_{_GS_SPLITS[split]}_annotation")
            folders = {"positive": True, "negative": False}
        elif subset == "whole":
            base = os.path.join(root, "whole_dataset", f"data_{_GS_SPLITS[split]}")
            folders = {"positive": True, "unlabel": False}
        else:
            raise ValueError(f"subset must be 'hand_labelled' or 'whole', got {subset!r}")
        if not os.path.isdir(base):
            raise FileNotFoundError(f"GO-Stanford folder {base!r} does not exist")
        images, labels, buildings, frames = [], [], [], []
        for folder, label in folders.items():
            for cam in cameras:
                path = os.path.join(base, f"{folder}_{cam}")
                if not os.path.isdir(path):
                    continue
                for name in sorted(os.listdir(path)):
                    m = _GS_NAME.match(name)
                    if not m:
                        continue
                    img = cv2.imread(os.path.join(path, name), cv2.IMREAD_COLOR)
                    if img is None or img.shape != (128, 128, 3):
                        raise OSError(f"{os.path.join(path, name)} is not a 128x128 colour image")
                    images.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
                    labels.append(label)
                    buildings.append(int(m["building"]))
                    frames.append(int(m["frame"]))
        if not images:
            raise ValueError(f"no img_build<X>_<frame>_<L|R>.jpg files under {base!r}")
        super().__init__(np.stack(images), np.array(labels))
        self.buildings, self.frames = np.array(buildings), np.array(frames)
