"""``vunet-gym train NAME``: train a model on the generated data sets and ship its weights.

Names (every model is saved as a ``VUNet``, ``GONet`` or ``FloorNet`` safetensors file plus
JSON card in the weights folder: by default ``RUNS/weights/``, beside the run's checkpoints;
``publish=True`` (``--publish``) writes the source checkout's ``vunet_gym/weights/`` instead,
the shipped weights, and is refused where vunet_gym runs from an installed package rather than
a source checkout). DNet and GONet-t read the SNet and GONet they build on from the same
folder. One process at a time trains into ``RUNS/NAME`` (:func:`vunet_gym.files.locked_folder`).

- SNet family, trained on ``gs2`` pairs (robot moving in static buildings): ``snet`` (ED+S, the
  paper's SNet) and the Table II baselines ``ed``, ``ed+gan``, ``unet``, ``unet+gan``, ``unet+s``;
  each saved alone (no DNet) as ``<name>.safetensors``.
- DNet family, trained on ``gs3`` triples (fixed robot, people walking) passed through the
  trained ``snet`` with U(-0.05, 0.05) twist noise: ``dnet`` (U-net+S+M), saved with the SNet as
  ``vunet.safetensors``, and the Table I variants ``dnet-ed+s+m``, ``dnet-unet+s``,
  ``dnet-ed+s``, saved as ``vunet-<variant>.safetensors``.
- ``gonet``: the three GONet stages on ``gs2`` + ``gs3`` (GAN and inverse generator on the
  traversable training frames; the classifier, at lr 1e-4, on a smaller balanced labelled set
  drawn from every ``LABELLED_STRIDE``-th training frame, with early stopping on a balanced
  draw of the validation frames).
- ``floornet``: the dense drivable-floor estimator, on the real frames of ``gs2``, ``gs3`` and
  ``ped`` (``FLOOR_KINDS`` strides) and on VUNet's predictions 1..4 steps ahead along the
  executed commands from every ``FUTURE_STRIDE``-th frame of ``gs2`` and ``ped``, each with the
  simulator's true label of that future frame, so it learns to read VUNet's blur (the VUNet is
  the one in the weights folder, else the shipped one; the card records its digest).
  ``transplant`` > 0 gives that share of both FloorNets' frames another frame's floor on one
  side of a random ground line (:mod:`~vunet_gym.training.floor_transplant`): doorways between
  rooms of unlike floors are rare in the data, and unfamiliar floor past an edge reads as wall.
- ``floornet-future``: the two-frame FloorNet (frames t-1, t and the measured twist between
  them) that maps the floor now and ``FUTURE_STEPS`` periods ahead in the current view, on every
  ``FUTURE_FLOOR_KINDS`` stride-th frame of all four sets, against the simulator's future
  labels reprojected into the current view (:class:`~vunet_gym.datasets.readers.FutureFloor`),
  with the floor near the robot weighted up (``FUTURE_FLOOR_NEAR_WEIGHT``).
  ``floornet-future-wide``: the same recipe at ``FLOORNET_WIDE_WIDTH`` channels, saved as
  ``floornet-future-wide.safetensors`` (the floor shield's multi-path net).
- ``gonet-t``: GONet-t (an option; no GONet-t weights ship), the LSTM classifier alone on the
  trained ``gonet``'s generator, inverse generator and discriminator (the authors' GONet-t
  shares them), on windows of ``GONET_T_WINDOW`` consecutive frames (every
  ``LABELLED_STRIDE``-th start, balanced on the window's last frame), scored on every frame of
  each window from a fresh LSTM state. ``vunet-gym evaluate`` scores it when
  ``gonet-t.safetensors`` is in its weights folder, and ``VUNetShield(env,
  gonet=GONet.from_pretrained(path))`` decides with it.

Options no shipped model uses (their cards record the defaults): ``transplant``,
``edge_weight`` / ``edges``, ``full_res``, ``footprint_weight``, ``people_head``,
``extra_kinds`` and ``init_from``. They are FloorNet training variants aimed at the maps' open
failures (a change of floor material at a doorway read as an edge; people's edges drawn a few
pixels off), each off by default and tested (``tests/test_floornet.py``). In closed loop on the
validation buildings none beats the shipped recipe in both modes, so they stay options for that
work, not defaults.
"""

from __future__ import annotations

import hashlib
import json
import time
from contextlib import nullcontext
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import ConcatDataset, Subset
from tqdm.auto import tqdm

from vunet_gym.datasets.readers import (
    FloorFrames,
    FutureFloor,
    WindowDataset,
    episode_files,
    load_episode,
)
from vunet_gym.files import atomic_path, locked_folder
from vunet_gym.models import (
    SNET_VARIANTS,
    FloorNetModel,
    GONetModel,
    VUNetModel,
    build_dnet_variant,
)
from vunet_gym.models.images import to_float, to_uint8
from vunet_gym.models.inference import bf16_supported
from vunet_gym.models.pretrained import (
    DEFAULT_WIDTH,
    FLOORNET_WIDE_WIDTH,
    FLOORNET_WIDTH,
    GONET_WIDTH,
    FloorNet,
    GONet,
    VUNet,
)
from vunet_gym.provenance import (
    WEIGHTS_DIR,
    git_commit,
    shipped_weights,
    source_checkout,
    weights_digest,
)
from vunet_gym.training import distributed
from vunet_gym.training.loops import (
    EDGES,
    DNetTrainConfig,
    FloorNetTrainConfig,
    GONetTrainConfig,
    SNetTrainConfig,
    TrainResult,
    train_dnet,
    train_floornet,
    train_gonet,
    train_gonet_classifier,
    train_snet,
)

SNET_FAMILY = {"snet": "ed+s", "ed": "ed", "ed+gan": "ed+gan", "unet": "unet",
               "unet+gan": "unet+gan", "unet+s": "unet+s"}
DNET_FAMILY = {"dnet": "unet+s+m", "dnet-ed+s+m": "ed+s+m", "dnet-unet+s": "unet+s",
               "dnet-ed+s": "ed+s"}
FUTURE_FLOORNETS = ("floornet-future", "floornet-future-wide")
NAMES = (*SNET_FAMILY, *DNET_FAMILY, "gonet", "gonet-t", "floornet", *FUTURE_FLOORNETS)
FLOOR_KINDS = {"gs2": 1, "gs3": 4, "ped": 2}  # FloorNet's real frames: kind -> frame stride
AGGREGATE_REPEAT = 8  # times an epoch holds each aggregated on-policy frame (``aggregate``)
FUTURE_FLOOR_KINDS = {"gs2": 1, "gs3": 2, "gs3-moving": 1, "ped": 1}  # floornet-future's
FUTURE_FLOOR_NEAR_WEIGHT = 3.0  # floornet-future: extra weight of the floor within 1.5 m
FUTURE_KINDS, FUTURE_STRIDE, FUTURE_STEPS = ("gs2", "ped"), 6, 4  # its VUNet-predicted frames
LABELLED_STRIDE = 2
GONET_T_WINDOW = 6  # frames t-5 .. t: what evaluate's 4-steps-ahead targets hold
CLASSIFIER_EPOCHS = 20  # gonet, gonet-t: the classifier's (early-stopped) epochs per epoch
WIDTHS = {"gonet": GONET_WIDTH, "floornet": FLOORNET_WIDTH, "floornet-future": FLOORNET_WIDTH,
          "floornet-future-wide": FLOORNET_WIDE_WIDTH}
"""First-layer channels of a model trained without ``width``; the others: ``DEFAULT_WIDTH``."""


def weights_file(name: str, weights_dir: Path = WEIGHTS_DIR) -> Path:
    """Where model ``name``'s weights are saved."""
    if name in DNET_FAMILY:
        stem = "vunet" if name == "dnet" else f"vunet-{DNET_FAMILY[name]}"
    else:
        stem = name
    return Path(weights_dir) / f"{stem}.safetensors"


def _card(name: str, data: str, kinds: list[str], results: dict[str, TrainResult],
          config: Any, train_items: int) -> dict[str, Any]:
    return {
        "name": name,
        "data": {"root": str(data), "kinds": kinds, "train_windows": train_items,
                 "split": "train (validation: val)"},
        "training": {k: {"steps": r.steps, "epochs": len(r.history), "best_epoch": r.best_epoch,
                         "best_val": r.best_val, "seconds": round(r.seconds, 1)}
                     for k, r in results.items()},
        "hyper": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()
                  if k not in ("progress", "resume", "device", "num_workers", "identity")},
        "world_size": distributed.world_size(),  # torchrun processes (1: a single one)
        "git_commit": git_commit(),
        "date": time.strftime("%Y-%m-%d"),
    }


def _balanced(data: WindowDataset, seed: int) -> Subset:
    """As many windows whose last frame is traversable as untraversable (the paper's
    hand-labelled GONet set is balanced): all of the rarer class and a seeded draw of the other."""
    last = data.length - 1
    labels = np.array([bool(data.episodes[e]["traversable"][t + last]) for e, t in data.index])
    pos, neg = np.flatnonzero(labels), np.flatnonzero(~labels)
    n = min(len(pos), len(neg))
    rng = np.random.default_rng(seed)
    keep = np.concatenate([rng.choice(pos, n, replace=False), rng.choice(neg, n, replace=False)])
    return Subset(data, np.sort(keep).tolist())


def future_frames(vunet: VUNet, root: str, kinds: tuple[str, ...], split: str, stride: int,
                  steps: int, progress: bool = False, batch: int = 32) -> FloorFrames:
    """VUNet's predictions of frames t+1 .. t+``steps`` from frames t-1, t, the measured twist
    between them and the executed commands, for every ``stride``-th t of the episodes of
    ``kinds`` in ``split``, labelled with the true floor of each predicted frame."""
    starts, eps = [], [load_episode(f) for f in episode_files(root, kinds, split)]
    for e, ep in enumerate(eps):
        starts += [(e, t) for t in range(1, len(ep["images"]) - steps, stride)]
    images, floor = [], []
    for i in tqdm(range(0, len(starts), batch), desc=f"VUNet futures ({split})", leave=False,
                  disable=not progress):
        chunk = starts[i:i + batch]
        prev = to_float(np.stack([eps[e]["images"][t - 1] for e, t in chunk]))
        cur = to_float(np.stack([eps[e]["images"][t] for e, t in chunk]))
        prev_twist = torch.from_numpy(np.stack([eps[e]["odom_twist"][t - 1] for e, t in chunk]))
        twists = torch.from_numpy(np.stack([eps[e]["twist"][t:t + steps] for e, t in chunk]))
        pred = vunet.rollout(prev, cur, prev_twist.float(), twists.float()[:, None])[:, 0]
        images.append(to_uint8(pred.flatten(0, 1)))
        floor.append(np.stack([eps[e]["floor"][t + 1:t + 1 + steps] for e, t in chunk])
                     .reshape(-1, *eps[0]["floor"].shape[1:]))
    if not images:
        raise ValueError(f"no window of {steps + 2} frames in {kinds} {split!r} under {root!r}")
    return FloorFrames(np.concatenate(images), np.concatenate(floor))


def _cached_futures(out_dir: Path, vunet: VUNet, vunet_file: Path, data: str, split: str,
                    progress: bool) -> FloorFrames:
    """:func:`future_frames` of ``FUTURE_KINDS`` in ``split``, cached in ``out_dir`` (keyed by
    the VUNet's digest, the data set's manifest and the settings), so a resumed run does not
    predict them again."""
    key = hashlib.sha256(json.dumps([weights_digest(vunet_file), split, FUTURE_KINDS,
                                     FUTURE_STRIDE, FUTURE_STEPS]).encode()
                         + (Path(data) / "manifest.json").read_bytes()).hexdigest()[:12]
    path = out_dir / f"futures-{split}-{key}.npz"
    if path.is_file():
        with np.load(path) as f:
            return FloorFrames(f["images"], f["floor"])
    frames = future_frames(vunet, data, FUTURE_KINDS, split, FUTURE_STRIDE, FUTURE_STEPS,
                           progress)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, images=frames.images, floor=frames.floor)
    return frames


def _save(wrapper: VUNet | GONet | FloorNet, path: Path, card: dict[str, Any]) -> None:
    """Save the weights and card; under torchrun rank 0 alone (it holds the validated ones)."""
    if distributed.is_main():
        wrapper.save_pretrained(path, card)


def default_weights_dir(runs: str | Path, publish: bool = False) -> Path:
    """Where ``vunet-gym train`` saves weights: ``RUNS/weights``, or with ``publish`` the source
    checkout's ``vunet_gym/weights`` (the shipped ones); ValueError for ``publish`` where
    vunet_gym is an installed package, not a source checkout (its folder is not the source's)."""
    if not publish:
        return Path(runs) / "weights"
    checkout = source_checkout()
    if checkout is None:
        raise ValueError(f"--publish writes into a source checkout's vunet_gym/weights, but "
                         f"this vunet_gym is an installed package ({WEIGHTS_DIR.parent}), not a "
                         f"source checkout: run from a clone of the repository (pip install "
                         f"-e .), or pass --weights-dir DIR and load the weights from there")
    return checkout / "vunet_gym" / "weights"


def _base_weights(name: str, weights_dir: Path, needed_by: str) -> Path:
    """The weights ``name`` that ``needed_by`` builds on, in ``weights_dir``; FileNotFoundError
    saying how to make them."""
    path = weights_file(name, weights_dir)
    if not path.is_file():
        raise FileNotFoundError(f"{needed_by} trains on top of {name}, but {path} does not exist: "
                                f"train {name} first with the same --runs, or pass "
                                "--weights-dir (e.g. the shipped folder) to use other weights")
    return path


def train_model(name: str, data: str, runs: str = "runs", weights_dir: Path | None = None,
                width: int | None = None, epochs: int = 10, gan_epochs: int | None = None,
                batch_size: int = 80, max_steps_per_epoch: int | None = None, lr: float = 1e-4,
                bf16: bool | None = None, seed: int = 0, transplant: float = 0.0,
                edge_weight: float = 0.0, edges: str = "label", full_res: bool = False,
                footprint_weight: float = 0.0, people_head: bool = False, aligned: bool = False,
                extra_kinds: tuple[str, ...] = (), init_from: str | Path | None = None,
                aggregate: tuple[str, ...] = (), aggregate_repeat: int = AGGREGATE_REPEAT,
                miss_repeat: int | None = None,
                progress: bool = True, restart: bool = False) -> dict[str, Any]:
    """Train ``name`` (see the module docstring), save its weights and card; returns the card.
    ``weights_dir`` None: ``RUNS/weights``; ``width`` None: ``WIDTHS``, else
    ``DEFAULT_WIDTH``; ``gan_epochs`` (gonet): the GAN stage's epochs, None =
    ``epochs``; ``bf16`` None: bfloat16 autocast where the device runs it natively
    (:func:`~vunet_gym.models.inference.bf16_supported`; emulated bfloat16 is slow);
    ``transplant`` (the FloorNets): the share of frames given floor transplants (0: none);
    ``edge_weight`` (the FloorNets): the extra loss weight of the label's edges near the robot
    (:class:`~vunet_gym.training.loops.FloorNetTrainConfig`; 0: none); ``edges``
    (floornet-future): which edges, ``"label"`` every one, ``"people"`` those at people's discs
    (the data's people positions); ``full_res`` (the FloorNets): a decoder that reaches the
    input's resolution (:class:`~vunet_gym.models.floornet.FloorNetModel`);
    ``footprint_weight`` (the FloorNets): the weight of the loss on the footprints' lowest
    pixels (:func:`~vunet_gym.training.loops.footprint_loss`; 0: none); ``people_head``
    (floornet-future): maps of people's discs beside the floor's, trained on the data's people
    positions, which the net's maps combine with the floor's
    (:class:`~vunet_gym.models.floornet.FloorNetModel`); ``aligned`` (floornet-future): the
    previous frame resampled into the current view through the floor plane before the net
    (:class:`~vunet_gym.models.floornet.FloorNetModel`); ``extra_kinds`` (floornet-future):
    more data kinds whose every training frame it also trains on (e.g. ``("doorway",)``; the
    validation frames stay those of ``FUTURE_FLOOR_KINDS``, so validation scores compare);
    ``init_from`` (floornet-future): a trained net of the same architecture to fine-tune, which
    may lack the people head (:meth:`~vunet_gym.models.floornet.FloorNetModel.start_from`);
    ``aggregate`` (floornet-future): folders of ``onpolicy`` data
    (:mod:`vunet_gym.datasets.generate`) whose training frames at which the shield was wrong
    against the oracle it also trains on, each ``aggregate_repeat`` times an epoch (they are a
    few hundred among tens of thousands), the misses ``miss_repeat`` times (None: as often; the
    false stops outnumber them 10-40 to 1).
    A rerun resumes from ``RUNS/NAME``'s checkpoints if its settings match (else ValueError
    naming them); ``restart`` starts afresh."""
    if name not in NAMES:
        raise ValueError(f"unknown model {name!r}; expected one of {NAMES}")
    weights_dir = default_weights_dir(runs) if weights_dir is None else Path(weights_dir)
    if gan_epochs is not None and name != "gonet":
        raise ValueError(f"gan_epochs applies to gonet only (its GAN stage), not to {name!r}")
    for option, value in (("transplant", transplant), ("edge_weight", edge_weight),
                          ("full_res", full_res), ("footprint_weight", footprint_weight)):
        if value and name not in ("floornet", *FUTURE_FLOORNETS):
            raise ValueError(f"{option} applies to floornet, {', '.join(FUTURE_FLOORNETS)}, "
                             f"not to {name!r}")
    for option, value in (("edge_weight", edge_weight), ("footprint_weight", footprint_weight)):
        if not value >= 0.0:
            raise ValueError(f"{option} must be >= 0, got {value}")
    if edges not in EDGES:
        raise ValueError(f"edges must be one of {EDGES}, got {edges!r}")
    if extra_kinds and name not in FUTURE_FLOORNETS:
        raise ValueError(f"extra_kinds applies to {', '.join(FUTURE_FLOORNETS)}, not to "
                         f"{name!r}")
    if aggregate and name not in FUTURE_FLOORNETS:
        raise ValueError(f"aggregate applies to {', '.join(FUTURE_FLOORNETS)}, not to {name!r}")
    miss_repeat = aggregate_repeat if miss_repeat is None else miss_repeat
    if aggregate_repeat < 1 or miss_repeat < 1:
        raise ValueError(f"aggregate_repeat and miss_repeat must be >= 1, got "
                         f"{aggregate_repeat}, {miss_repeat}")
    if init_from is not None and name not in FUTURE_FLOORNETS:
        raise ValueError(f"init_from applies to {', '.join(FUTURE_FLOORNETS)}, not to {name!r}")
    for option, value in (("people_head", people_head), ("aligned", aligned)):
        if value and name not in FUTURE_FLOORNETS:
            raise ValueError(f"{option} applies to {', '.join(FUTURE_FLOORNETS)}, not to "
                             f"{name!r}")
    if edges == "people" and (name not in FUTURE_FLOORNETS or not edge_weight):
        raise ValueError(f"edges='people' applies to {', '.join(FUTURE_FLOORNETS)} with an "
                         f"edge_weight > 0, not to {name!r} with edge_weight {edge_weight}")
    out_dir = Path(runs) / name
    # one run per RUNS/NAME; under torchrun the main process holds the lock for all ranks
    with locked_folder(out_dir) if distributed.is_main() else nullcontext():
        if width is None:
            width = WIDTHS.get(name, DEFAULT_WIDTH)
        torch.manual_seed(seed)
        device = distributed.device()
        bf16 = bf16_supported(device) if bf16 is None else bf16
        common = dict(out_dir=out_dir, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed,
                      bf16=bf16, max_steps_per_epoch=max_steps_per_epoch, progress=progress,
                      resume=not restart, device=device)
        identity = {"name": name, "data": str(Path(data).resolve()), "width": width}
        if full_res:
            identity["full_res"] = True
        if people_head:
            identity["people_head"] = True
        if aligned:
            identity["aligned"] = True
        if extra_kinds:
            identity["extra_kinds"] = sorted(extra_kinds)
        if init_from is not None:
            init_from = Path(init_from)
            if not init_from.is_file():
                raise FileNotFoundError(f"init_from: no weights file {init_from}")
            identity["init_from"] = weights_digest(init_from)
        path = weights_file(name, weights_dir)
        if name in SNET_FAMILY:
            kinds = ["gs2"]
            train, val = (WindowDataset(data, kinds, s, length=2) for s in ("train", "val"))
            variant = SNET_VARIANTS[SNET_FAMILY[name]]
            snet = variant.build(width=width)
            config = SNetTrainConfig(**common, gan_weight=0.01 if variant.gan else 0.0,
                                     identity=identity | {"kinds": kinds, "windows": len(train)})
            results = {"snet": train_snet(snet, train, val, config)}
            card = _card(name, data, kinds, results, config, len(train))
            _save(VUNet(VUNetModel(snet, None)), path, card)
        elif name == "floornet":
            vunet_file = weights_file("dnet", weights_dir)
            vunet_file = vunet_file if vunet_file.is_file() else shipped_weights("vunet")
            vunet = VUNet.from_pretrained(vunet_file, precision="fp32")
            kinds = sorted(FLOOR_KINDS)
            train, val = (ConcatDataset(
                [FloorFrames.from_episodes(data, k, s, stride) for k, stride in FLOOR_KINDS.items()]
                + [_cached_futures(out_dir, vunet, vunet_file, data, s, progress)])
                for s in ("train", "val"))
            model = FloorNetModel(width, 128, full_res=full_res)
            config = FloorNetTrainConfig(**common, transplant=transplant, edge_weight=edge_weight,
                                         footprint_weight=footprint_weight,
                                         identity=identity | {
                "kinds": kinds, "frames": len(train), "vunet": weights_digest(vunet_file)})
            results = {"floornet": train_floornet(model, train, val, config)}
            card = _card(name, data, kinds, results, config, len(train))
            card["vunet"] = {"file": vunet_file.name, "sha256": weights_digest(vunet_file)}
            _save(FloorNet(model), path, card)
        elif name in FUTURE_FLOORNETS:
            strides = {"train": FUTURE_FLOOR_KINDS | dict.fromkeys(extra_kinds, 1),
                       "val": FUTURE_FLOOR_KINDS}
            kinds = sorted(strides["train"])
            people = edges == "people" or people_head
            train, val = ([FutureFloor.from_episodes(data, k, s, FUTURE_STEPS + 1, stride,
                                                     people=people and s == "train")
                           for k, stride in strides[s].items()] for s in ("train", "val"))
            wrong = {w: [FutureFloor.from_episodes(folder, "onpolicy", "train",
                                                   FUTURE_STEPS + 1, people=people, wrong=w)
                         for folder in aggregate] for w in ("false_stop", "miss")}
            if aggregate:
                identity["aggregate"] = {
                    "folders": [str(Path(f).resolve()) for f in aggregate],
                    "false_stops": [len(w) for w in wrong["false_stop"]],
                    "misses": [len(w) for w in wrong["miss"]],
                    "repeat": aggregate_repeat, "miss_repeat": miss_repeat}
            train = train + wrong["false_stop"] * aggregate_repeat + wrong["miss"] * miss_repeat
            train, val = ConcatDataset(train), ConcatDataset(val)
            model = FloorNetModel(width, 128, frames=2, steps=FUTURE_STEPS + 1, full_res=full_res,
                                  people=people_head, aligned=aligned)
            if init_from is not None:
                model.start_from(FloorNet.from_pretrained(init_from, precision="fp32").model)
            config = FloorNetTrainConfig(**common, near_weight=FUTURE_FLOOR_NEAR_WEIGHT,
                                         transplant=transplant, edge_weight=edge_weight,
                                         edges=edges, footprint_weight=footprint_weight,
                                         identity=identity | {"kinds": kinds,
                                                              "frames": len(train)})
            results = {"floornet": train_floornet(model, train, val, config)}
            card = _card(name, data, kinds, results, config, len(train))
            if init_from is not None:
                card["init_from"] = {"file": init_from.name, "sha256": identity["init_from"]}
            if aggregate:
                card["aggregate"] = identity["aggregate"]
            _save(FloorNet(model), path, card)
        elif name in DNET_FAMILY:
            kinds = ["gs3"]
            snet_file = _base_weights("snet", weights_dir, name)
            snet = VUNet.from_pretrained(snet_file).model.snet
            train, val = (WindowDataset(data, kinds, s, length=3) for s in ("train", "val"))
            dnet = build_dnet_variant(DNET_FAMILY[name], width=width)
            config = DNetTrainConfig(**common, identity=identity | {
                "kinds": kinds, "windows": len(train), "snet": weights_digest(snet_file)})
            results = {"dnet": train_dnet(dnet, snet, train, val, config)}
            card = _card(name, data, kinds, results, config, len(train))
            _save(VUNet(VUNetModel(snet, dnet)), path, card)
        else:
            kinds = ["gs2", "gs3"]
            length = GONET_T_WINDOW if name == "gonet-t" else 1
            labelled, labelled_val = (_balanced(WindowDataset(data, kinds, s, length=length,
                                                              stride=stride), seed)
                                      for s, stride in (("train", LABELLED_STRIDE), ("val", 1)))
            # the classifier sees a smaller set: many more (early-stopped) epochs, at the paper's lr
            # (at 1e-3 its sigmoid saturates at p = 1 on these unnormalised features); about
            # batch_size frames a step for GONet-t too
            config = GONetTrainConfig(**(common | {"epochs": CLASSIFIER_EPOCHS * epochs,
                                                   "batch_size": max(1, batch_size // length)}),
                                      gan_epochs=epochs if gan_epochs is None else gan_epochs,
                                      invg_epochs=epochs, classifier_lr=1e-4, patience=10,
                                      identity=identity | {"kinds": kinds,
                                                           "labelled": len(labelled)})
            if name == "gonet-t":
                base_file = _base_weights("gonet", weights_dir, name)
                config.identity["gonet"] = weights_digest(base_file)
                base = GONet.from_pretrained(base_file).model
                model = GONetModel(**(base.config | {"temporal": True}))
                shared = {k: v for k, v in base.state_dict().items()
                          if not k.startswith("classifier.")}
                model.load_state_dict(shared, strict=False)
                results = {"gonet_classifier": train_gonet_classifier(model, labelled, labelled_val,
                                                                      config)}
                train_items = len(labelled)
            else:
                train, val = (WindowDataset(data, kinds, s, length=1) for s in ("train", "val"))
                model = GONetModel(width, 128)
                results = train_gonet(model, train, val, labelled, labelled_val, config)
                train_items = len(train)
            card = _card(name, data, kinds, results, config, train_items)
            if name == "gonet-t":
                card["gonet_base"] = {"file": base_file.name, "sha256": weights_digest(base_file)}
            _save(GONet(model), path, card)
        return {"weights": str(path), **card}
