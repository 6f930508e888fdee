"""Training loops for SNet (and its variants), DNet (and its variants), GONet and FloorNet;
data-agnostic.

A data set is any ``torch.utils.data.Dataset`` of *windows* of K consecutive frames::

    {"images": float32 (K, 3, S, S) in [-1, 1],   # frames t-1 .. t+K-2
     "twists": float32 (K, 2),                     # twists[i]: measured [v m/s, omega rad/s]
                                                   # executed between frame i and i+1
     "traversable": bool (K,)}

The paper's recipe: L1 loss, Adam at 1e-4, batch 80, horizontal flips with omega negated for SNet;
DNet on frames passed through the trained SNet with twists perturbed by U(-0.05, 0.05); GONet in
three stages (GAN on traversable frames, inverse generator with the generator frozen, classifier
on a small labelled set with early stopping). Every epoch is validated, logged to TensorBoard and
checkpointed atomically; a run started again with the same ``out_dir`` resumes after the last
finished epoch. A checkpoint records the run's settings (every config field but the epoch counts
and the bookkeeping ones, plus ``identity``: the data and model a recipe trains); resuming with
other settings raises ValueError naming them (``resume=False`` starts afresh instead), so a
changed lr or data set never continues an old optimiser state. More epochs extend a run. Each
epoch draws its randomness from generators seeded by (seed, stage, epoch), so a resumed run takes
the same draws as an uninterrupted one. The models end with the weights of their best validation
epoch.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader, Dataset, RandomSampler
from torch.utils.tensorboard import SummaryWriter
from tqdm.auto import tqdm

from vunet_gym.envs.constants import V_MAX, W_MAX
from vunet_gym.envs.lens import fisheye_directions
from vunet_gym.files import atomic_path
from vunet_gym.models.dnet import DNet
from vunet_gym.models.floornet import FloorNetModel, free_logits
from vunet_gym.models.footprint import floor_points, path_masks
from vunet_gym.models.gonet import NZ, Discriminator, GONetModel
from vunet_gym.models.snet import SNet
from vunet_gym.models.warp import identity_grid
from vunet_gym.training import distributed
from vunet_gym.training.floor_transplant import transplant_floor

Batch = dict[str, torch.Tensor]


@dataclass
class TrainConfig:
    """What every trainer shares.

    ``batch_size`` counts windows per optimiser step; each window gives all its consecutive
    examples (SNet: K-1 pairs, DNet: K-2 triples, GONet: K frames), so windows of K=2 (SNet) or
    K=3 (DNet) make it the number of examples (the paper: 80).
    """

    out_dir: Path
    epochs: int = 10
    batch_size: int = 80
    lr: float = 1e-4
    seed: int = 0
    bf16: bool = False  # bfloat16 autocast on CPU (outputs and losses stay float32)
    device: str = "cpu"
    max_steps_per_epoch: int | None = None  # cap on steps per epoch (None: whole data set)
    num_workers: int = 0
    resume: bool = True  # False: start afresh, discarding a checkpoint in out_dir
    progress: bool = True
    identity: dict[str, Any] = field(default_factory=dict)  # what is trained on what (recipes)

    def settings(self) -> dict[str, Any]:
        """What a resumed run must share with the checkpoint: every field but the epoch counts
        (more epochs extend a run) and the bookkeeping ones, JSON-like."""
        skip = {"out_dir", "resume", "progress", "num_workers", "device"}
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()
                if k not in skip and not k.endswith("epochs")}


@dataclass
class SNetTrainConfig(TrainConfig):
    """SNet and the SNet-variant baselines; ``gan_weight`` > 0 adds the "+GAN" adversarial term
    (weight relative to L1, 0.01 = pix2pix's 1:100).

    ``grid_warmup_steps`` (not in the paper; 0 = plain L1): for the first steps, sampling
    variants also get L1(grid at zero twist, identity grid). The decoder must produce absolute
    coordinates from a 1x1 code, and starts by sampling the image centre everywhere; from there
    the image loss alone finds the identity grid slowly and sometimes stalls, while this term
    teaches it in a few hundred steps (at zero twist the view does not change)."""

    flip: bool = True
    gan_weight: float = 0.0
    grid_warmup_steps: int = 500


@dataclass
class DNetTrainConfig(TrainConfig):
    """DNet and its variants; twists through the frozen SNet get U(-perturbation, +perturbation)
    noise on v and omega."""

    perturbation: float = 0.05
    flip: bool = False


@dataclass
class GONetTrainConfig(TrainConfig):
    """The three GONet stages; ``epochs`` is the classifier's maximum (early stopping with
    ``patience`` epochs on the validation MSE). The DCGAN recipe (Adam 2e-4, beta1 0.5,
    weight decay 1e-5, z ~ U(-1, 1), 2-class softmax discriminator) is the Chainer DCGAN the
    authors' code is forked from; ``invg_lambda`` weighs the discriminator-feature term of the
    inverse generator's loss against the pixel residual (AnoGAN's 0.1; the paper's value is not
    public)."""

    gan_epochs: int = 10
    gan_lr: float = 2e-4
    gan_beta1: float = 0.5
    gan_weight_decay: float = 1e-5
    invg_epochs: int = 10
    invg_lambda: float = 0.1
    classifier_lr: float | None = None  # None: ``lr``
    patience: int = 5
    flip: bool = True


@dataclass
class TrainResult:
    """What a stage did: per-epoch history (train means, ``val``), the best epoch (1-based) and
    its validation value (lower is better; None without validation), and wall time."""

    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int | None = None
    best_val: float | None = None
    seconds: float = 0.0
    steps: int = 0


def _epoch_generator(seed: int, stage: str, epoch: int) -> torch.Generator:
    words = [seed, *stage.encode(), epoch]
    return torch.Generator().manual_seed(int(np.random.SeedSequence(words).generate_state(1)[0]))


def _atomic_save(obj: Any, path: Path) -> None:
    """torch.save ``obj`` to ``path`` atomically; under torchrun rank 0 alone writes."""
    if not distributed.is_main():
        return
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _state(modules: dict[str, nn.Module]) -> dict[str, dict[str, torch.Tensor]]:
    return {k: {n: t.detach().clone() for n, t in m.state_dict().items()}
            for k, m in modules.items()}


def _num(t: torch.Tensor) -> float:
    return float(t.detach())


def _l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return (pred.float() - target.float()).abs().mean()


def _flip(images: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mirror the images (N, ..., W) where ``mask`` (N,) is True."""
    return torch.where(mask.view(-1, *[1] * (images.ndim - 1)), images.flip(-1), images)


@dataclass
class _Stage:
    """One optimisation stage: the modules it trains, a step and a validation (lower = better)."""

    name: str
    modules: dict[str, nn.Module]
    optimizers: dict[str, torch.optim.Optimizer]
    step: Callable[[Batch, torch.Generator, int], dict[str, float]]  # (batch, rng, global step)
    validate: Callable[[], float] | None
    epochs: int
    patience: int | None = None


def _loader(data: Dataset, config: TrainConfig, gen: torch.Generator | None) -> DataLoader:
    """All of ``data`` in order (``gen`` None) or shuffled by ``gen``; under torchrun, with
    ``gen``, this rank's share of each global batch (:mod:`vunet_gym.training.distributed`)."""
    sampler = RandomSampler(data, generator=gen) if gen is not None else None
    batch_size = config.batch_size
    if gen is not None and distributed.world_size() > 1:
        sampler = distributed.EpochShardSampler(data, gen)
        batch_size = distributed.local_batch(config.batch_size)
    return DataLoader(data, batch_size=batch_size, sampler=sampler,
                      num_workers=config.num_workers, drop_last=False)


def _to(batch: Batch, device: str) -> Batch:
    return {k: v.to(device) for k, v in batch.items()}


def _run(stage: _Stage, train: Dataset, config: TrainConfig) -> TrainResult:
    """Train ``stage`` for its epochs with per-epoch validation, logging and checkpoints."""
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / f"{stage.name}.ckpt.pt"
    result = TrainResult()
    start, global_step, done, best_state = 0, 0, False, None
    if config.resume and ckpt_path.is_file():
        ckpt = torch.load(ckpt_path, weights_only=True)
        _check_settings(ckpt_path, ckpt.get("settings"), config.settings())
        for k, m in stage.modules.items():
            m.load_state_dict(ckpt["modules"][k])
        for k, o in stage.optimizers.items():
            o.load_state_dict(ckpt["optimizers"][k])
        start, global_step, done = ckpt["epoch"], ckpt["global_step"], ckpt["done"]
        best_state = ckpt["best_state"]
        result = TrainResult(ckpt["history"], ckpt["best_epoch"], ckpt["best_val"],
                             ckpt["seconds"], global_step)
    hooks = distributed.synchronise(stage.modules, stage.optimizers)  # under torchrun
    writer = (SummaryWriter(str(out / "tb" / stage.name), purge_step=global_step or None)
              if distributed.is_main() else distributed.NoWriter())
    stale = 0 if result.best_epoch is None else start - result.best_epoch
    try:
        for epoch in range(start, stage.epochs):
            if done:
                break
            t0 = time.perf_counter()
            gen = _epoch_generator(config.seed, stage.name, epoch)
            torch.manual_seed(int(torch.randint(2**62, (1,), generator=gen)))  # dropout etc.
            for m in stage.modules.values():
                m.train()
            sums: dict[str, float] = {}
            n = 0
            loader = _loader(train, config, gen)
            total = len(loader) if config.max_steps_per_epoch is None else min(
                len(loader), config.max_steps_per_epoch)
            bar = tqdm(islice(loader, total), total=total, leave=False,
                       desc=f"{stage.name} {epoch + 1}/{stage.epochs}",
                       disable=not (config.progress and distributed.is_main()))
            for batch in bar:
                logs = stage.step(_to(batch, config.device), gen, global_step)
                if not logs:  # nothing to learn from in this batch (e.g. no traversable frame)
                    continue
                global_step += 1
                for k, v in logs.items():
                    sums[k] = sums.get(k, 0.0) + v
                    writer.add_scalar(f"train/{k}", v, global_step)
                n += 1
                bar.set_postfix({k: f"{v:.4f}" for k, v in logs.items()})
            row = {k: v / max(n, 1) for k, v in sums.items()}
            if stage.validate is not None:
                for m in stage.modules.values():
                    m.eval()
                row["val"] = distributed.main_value(stage.validate)
                writer.add_scalar("val/loss", row["val"], global_step)
                if result.best_val is None or row["val"] < result.best_val:
                    result.best_val, result.best_epoch = row["val"], epoch + 1
                    best_state, stale = _state(stage.modules), 0
                else:
                    stale += 1
                done = stage.patience is not None and stale >= stage.patience
            result.history.append(row)
            result.seconds += time.perf_counter() - t0
            result.steps = global_step
            _atomic_save({
                "settings": config.settings(),
                "modules": _state(stage.modules),
                "optimizers": {k: o.state_dict() for k, o in stage.optimizers.items()},
                "epoch": epoch + 1, "global_step": global_step, "done": done,
                "history": result.history, "best_epoch": result.best_epoch,
                "best_val": result.best_val, "best_state": best_state,
                "seconds": result.seconds,
            }, ckpt_path)
    finally:
        writer.close()
        for hook in hooks:
            hook.remove()
    if best_state is not None:
        for k, m in stage.modules.items():
            m.load_state_dict(best_state[k])
    for m in stage.modules.values():
        m.eval()
    return result


def _check_settings(path: Path, saved: dict[str, Any] | None, now: dict[str, Any]) -> None:
    """ValueError naming the settings in which checkpoint ``path`` differs from ``now``."""
    if saved == now:
        return
    if saved is None:
        raise ValueError(f"{path} records no settings (made by an older vunet-gym): start "
                         "afresh (--restart, or resume=False) or use another run folder")
    changed = sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k))
    raise ValueError(f"{path} was trained with other settings ("
                     + "; ".join(f"{k}: {saved.get(k)!r} there, {now.get(k)!r} now"
                                 for k in changed)
                     + "): pass the same settings to resume, start afresh (--restart, or "
                     "resume=False), or use another run folder")


def _autocast(config: TrainConfig) -> torch.autocast:
    return torch.autocast(torch.device(config.device).type, torch.bfloat16, enabled=config.bf16)


def _mean_over(data: Dataset, config: TrainConfig, fn: Callable[[Batch], torch.Tensor]) -> float:
    """Example-weighted mean of ``fn(batch)`` (a per-example tensor) over a data set."""
    total, count = 0.0, 0
    with torch.no_grad(), _autocast(config):
        for batch in _loader(data, config, None):
            values = fn(_to(batch, config.device)).float()
            total, count = total + float(values.sum()), count + values.numel()
    return total / max(count, 1)


# --- SNet -------------------------------------------------------------------------------------


def _pairs(batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """All consecutive (source, twist, target) pairs of a batch of windows, flattened."""
    images, twists = batch["images"], batch["twists"]
    return (images[:, :-1].flatten(0, 1), twists[:, :-1].flatten(0, 1),
            images[:, 1:].flatten(0, 1))


def _dis_loss(dis: Discriminator, images: torch.Tensor, label: int) -> torch.Tensor:
    """2-class softmax cross-entropy of the discriminator; class 0 = real, 1 = generated."""
    target = torch.full((len(images),), label, dtype=torch.long, device=images.device)
    return F.cross_entropy(dis.logits(dis.features(images)).float(), target)


def _adversarial_step(
    dis: Discriminator, opt: torch.optim.Optimizer, real: torch.Tensor, fake: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Update the discriminator on real vs ``fake`` (detached), then return (its loss, the
    generator's loss that ``fake`` be taken for real) with the updated discriminator."""
    d_loss = _dis_loss(dis, real, 0) + _dis_loss(dis, fake.detach(), 1)
    opt.zero_grad()
    d_loss.backward()
    opt.step()
    return d_loss.detach(), _dis_loss(dis, fake, 0)


def train_snet(
    model: SNet, train: Dataset, val: Dataset, config: SNetTrainConfig
) -> TrainResult:
    """Train SNet (or an SNet variant) on consecutive pairs: L1(model(frame i, twist i), frame
    i+1), flips with omega negated. Validation: mean L1 on [0, 1] over the val pairs."""
    model.to(config.device)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    modules: dict[str, nn.Module] = {"snet": model}
    optimizers: dict[str, torch.optim.Optimizer] = {"snet": opt}
    dis = None
    if config.gan_weight > 0:
        image_size = model.config["image_size"]
        dis = Discriminator(model.config["width"], image_size).to(config.device)
        modules["dis"] = dis
        optimizers["dis"] = torch.optim.Adam(dis.parameters(), lr=config.lr, betas=(0.5, 0.999))

    warmup = config.grid_warmup_steps if model.sampling else 0
    size = model.config["image_size"]
    identity = identity_grid(size, size, config.device)

    def step(batch: Batch, gen: torch.Generator, index: int) -> dict[str, float]:
        src, tw, tgt = _pairs(batch)
        if config.flip:
            mask = (torch.rand(len(src), generator=gen) < 0.5).to(src.device)
            src, tgt = _flip(src, mask), _flip(tgt, mask)
            tw = tw * torch.where(mask[:, None], torch.tensor([1.0, -1.0], device=tw.device), 1.0)
        with _autocast(config):
            features = model.encode(src)
            pred = model.decode(features, src, tw)
            l1 = _l1(pred, tgt)
            logs = {"l1": _num(l1)}
            loss = l1
            if index < warmup:
                grid_l1 = _l1(model.raw(features, torch.zeros_like(tw)), identity.expand_as(
                    pred[:, :2]))
                loss = loss + grid_l1
                logs["grid_l1"] = _num(grid_l1)
            if dis is not None:
                d_loss, g_adv = _adversarial_step(dis, optimizers["dis"], tgt, pred)
                loss = l1 + config.gan_weight * g_adv
                logs |= {"d_loss": _num(d_loss), "g_adv": _num(g_adv)}
        opt.zero_grad()
        loss.backward(inputs=list(model.parameters()))
        opt.step()
        return logs

    def validate() -> float:
        def l1s(batch: Batch) -> torch.Tensor:
            src, tw, tgt = _pairs(batch)
            return (model(src, tw) - tgt).abs().mean(dim=(1, 2, 3)) / 2
        return _mean_over(val, config, l1s)

    return _run(_Stage("snet", modules, optimizers, step, validate, config.epochs), train, config)


# --- DNet -------------------------------------------------------------------------------------


def _dnet_inputs(
    batch: Batch, snet: SNet | None, noise: float, gen: torch.Generator | None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(previous-warped, current-warped, target) for all triples (i, i+1, i+2) of the windows.

    With ``snet`` (frozen), as in a VUNet step: previous -> S(prev, twist_i + e1) ->
    S(., twist_i+1 + e2), current -> S(cur, twist_i+1 + e2), e ~ U(-noise, noise) per example
    and component (no noise without ``gen``). Without ``snet`` the raw frames.
    """
    images, twists = batch["images"], batch["twists"]
    prev, cur, tgt = (images[:, i:images.shape[1] - 2 + i].flatten(0, 1) for i in range(3))
    if snet is None:
        return prev, cur, tgt
    tw_prev = twists[:, :-2].flatten(0, 1)
    tw_next = twists[:, 1:-1].flatten(0, 1)
    if gen is not None:
        e = (torch.rand(2, *tw_prev.shape, generator=gen) * 2 - 1) * noise
        e = e.to(tw_prev.device)
        tw_prev, tw_next = tw_prev + e[0], tw_next + e[1]
    with torch.no_grad():
        xkp = snet(prev, tw_prev)
        warped = snet(torch.cat((xkp, cur)), torch.cat((tw_next, tw_next)))
    genkf, gencf = warped.chunk(2)
    return genkf, gencf, tgt


def train_dnet(
    model: DNet, snet: SNet | None, train: Dataset, val: Dataset, config: DNetTrainConfig
) -> TrainResult:
    """Train DNet (or a variant) on triples: L1(model(prev', cur'), next). ``snet``: the trained
    SNet the inputs pass through (frozen, with perturbed twists); None = raw frames (Table I's
    fixed-robot setting). Validation: mean L1 on [0, 1], without perturbation."""
    model.to(config.device)
    if snet is not None:
        snet.to(config.device).eval().requires_grad_(False)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)

    def step(batch: Batch, gen: torch.Generator, _: int) -> dict[str, float]:
        if config.flip:
            mask = (torch.rand(len(batch["images"]), generator=gen) < 0.5)
            mask = mask.to(batch["images"].device)
            sign = torch.where(mask[:, None, None], torch.tensor([1.0, -1.0]).to(mask.device), 1.0)
            batch = {**batch, "images": _flip(batch["images"], mask),
                     "twists": batch["twists"] * sign}
        with _autocast(config):
            prev, cur, tgt = _dnet_inputs(batch, snet, config.perturbation, gen)
            loss = _l1(model(prev, cur), tgt)
        opt.zero_grad()
        loss.backward()
        opt.step()
        return {"l1": _num(loss)}

    def validate() -> float:
        def l1s(batch: Batch) -> torch.Tensor:
            prev, cur, tgt = _dnet_inputs(batch, snet, 0.0, None)
            return (model(prev, cur) - tgt).abs().mean(dim=(1, 2, 3)) / 2
        return _mean_over(val, config, l1s)

    stage = _Stage("dnet", {"dnet": model}, {"dnet": opt}, step, validate, config.epochs)
    return _run(stage, train, config)


# --- FloorNet ---------------------------------------------------------------------------------


@dataclass
class FloorNetTrainConfig(TrainConfig):
    """FloorNet on frames ``{"image": (3, S, S) in [-1, 1], "floor": (S, S) bool}`` or, for the
    two-frame future variant, :class:`~vunet_gym.datasets.readers.FutureFloor` items; horizontal
    flips mirror images and labels together (and negate the twist's omega). ``near_weight``:
    extra loss weight of the pixels whose floor lies within ``NEAR_RANGE`` of the robot, where
    the footprints are (0: every lens pixel alike). ``edge_weight``: extra loss weight of those
    near pixels within ``EDGE_PX`` pixels of an edge of the label (floor beside not floor), where
    a footprint's lowest pixel is decided; ``edges``: which edges, ``"label"`` every one,
    ``"people"`` only those at people's discs (items with ``"person"`` masks). ``transplant``:
    the share of frames whose floor on one side of a random ground line is another frame's
    floor (:func:`~vunet_gym.training.floor_transplant.transplant_floor`).
    ``footprint_weight``: weight of a second loss on what the floor shield decides from the
    maps (:func:`footprint_loss`; 0: none)."""

    flip: bool = True
    near_weight: float = 0.0
    edge_weight: float = 0.0
    edges: str = "label"
    transplant: float = 0.0
    footprint_weight: float = 0.0

    def __post_init__(self) -> None:
        if self.edges not in EDGES:
            raise ValueError(f"edges must be one of {EDGES}, got {self.edges!r}")
        if not self.footprint_weight >= 0.0:
            raise ValueError(f"footprint_weight must be >= 0, got {self.footprint_weight}")


NEAR_RANGE = 1.5  # metres: FloorNetTrainConfig.near_weight's region
EDGE_PX = 2  # pixels: FloorNetTrainConfig.edge_weight's band either side of a label edge
EDGES = ("label", "people")  # FloorNetTrainConfig.edges
FOOTPRINT_TWISTS = np.array([(v, w) for v in (V_MAX, V_MAX / 2, V_MAX / 4)
                             for w in (-W_MAX, -W_MAX / 2, 0.0, W_MAX / 2, W_MAX)])
"""(15, 2) [v m/s, omega rad/s]: the held twists whose footprints :func:`footprint_loss` scores
(forward at full, half and quarter speed, straight and turning both ways: a set that horizontal
flips map onto itself)."""


def footprint_loss(logits: torch.Tensor, floor: torch.Tensor, valid: torch.Tensor,
                   masks: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of the shield's question, "is this footprint all floor?": for every
    footprint ``masks`` (M, K, P) bool over P chosen pixels (map k's footprint of held twist m),
    the lowest of ``logits`` (N, K, P) over its valid pixels against the lowest label there
    (``floor`` (N, K, P) in {0, 1}, ``valid`` (N, K, P) bool); footprints with no valid pixel
    are left out. The minimum is what the floor shield thresholds, so one low pixel in a free
    footprint (a false stop) and one high pixel on an obstacle (a miss) each cost as much as
    the whole footprint does."""
    inside = masks[None] & valid[:, None]  # (N, M, K, P)
    seen = inside.any(dim=-1)
    if not seen.any():
        return logits.sum() * 0.0
    low = torch.where(inside, logits[:, None], torch.inf).amin(dim=-1)
    truth = torch.where(inside, floor[:, None], 1.0).amin(dim=-1)
    return F.binary_cross_entropy_with_logits(low[seen], truth[seen])


def floor_iou(probabilities: torch.Tensor, floor: torch.Tensor, valid: torch.Tensor,
              threshold: float = 0.5) -> tuple[float, float]:
    """(intersection, union) pixel counts of ``probabilities`` > ``threshold`` and the label
    ``floor`` (both (N, ..., S, S)) over the ``valid`` pixels (broadcast against them)."""
    pred, true = (probabilities > threshold) & valid, (floor == 1) & valid
    return float((pred & true).sum()), float((pred | true).sum())


def _floor_batch(batch: Batch, lens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Labels (N, K, S, S) float and their valid pixels (N, K, S, S) bool (inside the lens and
    not ``IGNORE``) of a FloorFrames or FutureFloor batch."""
    from vunet_gym.datasets.readers import IGNORE

    floor = batch["floor"]
    floor = floor[:, None] if floor.ndim == 3 else floor
    floor = floor.to(torch.uint8)
    return floor.float(), lens & (floor != IGNORE)


def _weighted_bce(logits: torch.Tensor, target: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of ``logits`` against ``target`` in [0, 1], averaged with the pixel
    weights ``w`` (broadcast against them; weights summing under 1 count as 1)."""
    per_pixel = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    return (per_pixel * w).sum() / w.sum().clamp_min(1.0)


def _within_px(x: torch.Tensor, px: int) -> torch.Tensor:
    """(N, K, S, S) bool: some True pixel of ``x`` (N, K, S, S) within ``px`` pixels (a
    (2 px + 1)^2 window)."""
    return F.max_pool2d(x.float().flatten(0, 1)[:, None], 2 * px + 1, 1, px).view(x.shape) > 0


def label_edges(floor: torch.Tensor, valid: torch.Tensor, px: int = EDGE_PX,
                around: torch.Tensor | None = None) -> torch.Tensor:
    """(N, K, S, S) bool: valid pixels with both a floor and a not-floor valid pixel within
    ``px`` pixels (a (2 px + 1)^2 window) of labels ``floor`` (N, K, S, S) in {0, 1}, and, given
    ``around`` (N, K, S, S) bool, a pixel of ``around`` too."""
    is_floor = (floor == 1) & valid
    edges = valid & _within_px(is_floor, px) & _within_px(valid & ~is_floor, px)
    return edges if around is None else edges & _within_px(around, px)


def train_floornet(model: FloorNetModel, train: Dataset, val: Dataset,
                   config: FloorNetTrainConfig) -> TrainResult:
    """Train FloorNet with per-pixel binary cross-entropy over the labelled pixels of the lens
    circle (pixels outside it are black in every frame and carry no label), every map of the
    future variant alike; a model with ``people`` maps adds their cross-entropy against the
    items' ``"person"`` masks, on the same pixels and weights. Validation: 1 - IoU of the floor
    (probability > 0.5, with people's maps: of floor and no person) over the val frames and
    maps, so lower is better."""
    model.to(config.device)
    size = model.config["image_size"]
    lens = torch.from_numpy(fisheye_directions(size)[1]).to(config.device)
    points, down = floor_points(size)
    ground = torch.from_numpy(points).float().to(config.device)
    near = torch.from_numpy(down & (np.hypot(points[..., 0], points[..., 1]) < NEAR_RANGE))
    near = near.float().to(config.device)
    weight = 1.0 + config.near_weight * near
    if config.footprint_weight:  # the footprints, on the P pixels any of them covers
        masks = torch.from_numpy(path_masks(FOOTPRINT_TWISTS, model.steps, size=size)).flatten(2)
        pixels = masks.any(dim=0).any(dim=0).nonzero()[:, 0]
        masks, pixels = masks[..., pixels].to(config.device), pixels.to(config.device)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)

    def logits_of(batch: Batch) -> torch.Tensor:
        out = model(batch["image"], batch.get("twist"))
        return out[:, None] if out.ndim == 3 else out

    def person_loss(person_logits: torch.Tensor, batch: Batch, w: torch.Tensor) -> torch.Tensor:
        if "person" not in batch:
            raise ValueError("a FloorNet with people's maps trains on items with 'person' "
                             "masks (FutureFloor.from_episodes(..., people=True))")
        return _weighted_bce(person_logits, batch["person"].float(), w)

    def step(batch: Batch, gen: torch.Generator, _: int) -> dict[str, float]:
        batch = dict(batch)
        if config.flip:
            mask = (torch.rand(len(batch["image"]), generator=gen) < 0.5).to(config.device)
            for key in ("image", "floor", "person"):
                if key in batch:
                    batch[key] = _flip(batch[key], mask)
            if "twist" in batch:
                sign = torch.where(mask, -1.0, 1.0)
                batch["twist"] = batch["twist"] * torch.stack([torch.ones_like(sign), sign], 1)
        floor, valid = _floor_batch(batch, lens)
        if config.transplant:
            batch["image"] = transplant_floor(batch["image"], floor[:, 0] == 1, ground, gen,
                                              config.transplant, batch.get("twist"))
        with _autocast(config):
            logits, person = model.parts(batch["image"], batch.get("twist"))
        w = weight * valid
        terms = {}
        if person is not None:  # people's discs, on the floor's pixels and weights
            people = person_loss(person, batch, w)
            terms["person"] = _num(people)
        if config.edge_weight:
            around = batch["person"] if config.edges == "people" else None
            w = w + config.edge_weight * near * label_edges(floor, valid, around=around)
        loss = _weighted_bce(logits, floor, w)
        terms["bce"] = _num(loss)
        if person is not None:
            loss = loss + people
            logits = free_logits(logits, person)  # the maps the footprint loss scores
        if config.footprint_weight:
            fp = footprint_loss(*(t.flatten(2)[..., pixels]
                                  for t in (logits, floor, valid)), masks)
            loss = loss + config.footprint_weight * fp
            terms["footprint"] = _num(fp)
        opt.zero_grad()
        loss.backward()
        opt.step()
        return terms

    def validate() -> float:
        inter = union = 0.0
        with torch.no_grad(), _autocast(config):
            for batch in _loader(val, config, None):
                batch = _to(batch, config.device)
                floor, valid = _floor_batch(batch, lens)
                i, u = floor_iou(torch.sigmoid(logits_of(batch).float()), floor, valid)
                inter, union = inter + i, union + u
        return 1.0 - inter / max(union, 1.0)

    stage = _Stage("floornet", {"floornet": model}, {"floornet": opt}, step, validate,
                   config.epochs)
    return _run(stage, train, config)


# --- GONet ------------------------------------------------------------------------------------


def _frames(batch: Batch, traversable_only: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """All frames of a batch of windows (N, 3, S, S) and their labels (N,) float."""
    images, labels = batch["images"].flatten(0, 1), batch["traversable"].flatten(0, 1)
    if traversable_only:
        images, labels = images[labels], labels[labels]
    return images, labels.float()


def train_gonet(
    model: GONetModel,
    traversable: Dataset,
    traversable_val: Dataset,
    labelled: Dataset,
    labelled_val: Dataset,
    config: GONetTrainConfig,
) -> dict[str, TrainResult]:
    """GONet's three stages; returns their results by name ("gonet_gan", "gonet_invg",
    "gonet_classifier").

    1. DCGAN (generator + discriminator) on the traversable frames of ``traversable``.
    2. Inverse generator, generator and discriminator frozen:
       (1 - lambda) |x - G(E(x))| + lambda |D_f(x) - D_f(G(E(x)))| on traversable frames
       (validation: the same on ``traversable_val``).
    3. Classifier on ``labelled``, early stopping on ``labelled_val``
       (:func:`train_gonet_classifier`).
    """
    model.to(config.device)
    gen, invg, dis = model.gen, model.invg, model.dis
    results: dict[str, TrainResult] = {}

    def flip_frames(x: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        if not config.flip:
            return x
        return _flip(x, (torch.rand(len(x), generator=g) < 0.5).to(x.device))

    # 1. DCGAN
    adam = dict(lr=config.gan_lr, betas=(config.gan_beta1, 0.999),
                weight_decay=config.gan_weight_decay)
    opt_g, opt_d = torch.optim.Adam(gen.parameters(), **adam), torch.optim.Adam(
        dis.parameters(), **adam)

    def gan_step(batch: Batch, g: torch.Generator, _: int) -> dict[str, float]:
        real, _ = _frames(batch, traversable_only=True)
        if len(real) < 2:
            return {}
        real = flip_frames(real, g)
        z = (torch.rand(len(real), NZ, generator=g) * 2 - 1).to(real.device)
        with _autocast(config):
            d_loss, g_loss = _adversarial_step(dis, opt_d, real, gen(z).float())
        opt_g.zero_grad()
        g_loss.backward(inputs=list(gen.parameters()))
        opt_g.step()
        return {"d_loss": _num(d_loss), "g_loss": _num(g_loss)}

    stage = _Stage("gonet_gan", {"gen": gen, "dis": dis}, {"gen": opt_g, "dis": opt_d},
                   gan_step, None, config.gan_epochs)
    results[stage.name] = _run(stage, traversable, config)

    # 2. inverse generator
    gen.requires_grad_(False)
    dis.requires_grad_(False)
    opt_e = torch.optim.Adam(invg.parameters(), lr=config.lr)
    lam = config.invg_lambda

    def invg_loss(x: torch.Tensor) -> torch.Tensor:
        """Per-image loss (N,); ``gen`` and ``dis`` are in eval mode since stage 1 ended."""
        regen = gen(invg(x)).float()
        pixel = (x - regen).abs().mean(dim=(1, 2, 3))
        feats = dis.features(torch.cat((x, regen))).float()
        real, fake = feats.chunk(2)
        return (1 - lam) * pixel + lam * (real - fake).abs().mean(dim=(1, 2, 3))

    def invg_step(batch: Batch, g: torch.Generator, _: int) -> dict[str, float]:
        x, _ = _frames(batch, traversable_only=True)
        if len(x) < 2:
            return {}
        with _autocast(config):
            loss = invg_loss(flip_frames(x, g)).mean()
        opt_e.zero_grad()
        loss.backward()
        opt_e.step()
        return {"loss": _num(loss)}

    def invg_val() -> float:
        return _mean_over(traversable_val, config,
                          lambda b: invg_loss(_frames(b, traversable_only=True)[0]))

    stage = _Stage("gonet_invg", {"invg": invg}, {"invg": opt_e}, invg_step, invg_val,
                   config.invg_epochs)
    results[stage.name] = _run(stage, traversable, config)

    results["gonet_classifier"] = train_gonet_classifier(model, labelled, labelled_val, config)
    return results


def train_gonet_classifier(
    model: GONetModel, labelled: Dataset, labelled_val: Dataset, config: GONetTrainConfig
) -> TrainResult:
    """GONet's stage 3 alone: the classifier on the labelled windows of ``labelled`` with the
    generator, inverse generator and discriminator frozen (MSE of p against 1 = traversable, as
    in the authors' evaluation), early stopping on ``labelled_val``'s MSE. GONet-t
    (``model.temporal``) runs its LSTM over each window from a fresh state and is scored on
    every frame of it."""
    model.to(config.device)
    for frozen in (model.gen, model.invg, model.dis):  # eval: BatchNorm keeps its statistics
        frozen.requires_grad_(False).eval()
    opt_c = torch.optim.Adam(model.classifier.parameters(), lr=config.classifier_lr or config.lr)

    def squared_errors(batch: Batch, g: torch.Generator | None) -> torch.Tensor:
        images, labels = batch["images"], batch["traversable"].float()
        if g is not None and config.flip:
            images = _flip(images, (torch.rand(len(images), generator=g) < 0.5).to(
                images.device))
        if not model.temporal:
            p, _ = model(images.flatten(0, 1))
            return (p - labels.flatten()) ** 2
        state, errors = None, []
        for t in range(images.shape[1]):
            p, state = model(images[:, t], state)
            errors.append((p - labels[:, t]) ** 2)
        return torch.stack(errors, dim=1).flatten()

    def classifier_step(batch: Batch, g: torch.Generator, _: int) -> dict[str, float]:
        with _autocast(config):
            loss = squared_errors(batch, g).mean()
        opt_c.zero_grad()
        loss.backward()
        opt_c.step()
        return {"mse": _num(loss)}

    def classifier_val() -> float:
        return _mean_over(labelled_val, config, lambda b: squared_errors(b, None))

    stage = _Stage("gonet_classifier", {"classifier": model.classifier}, {"classifier": opt_c},
                   classifier_step, classifier_val, config.epochs, config.patience)
    result = _run(stage, labelled, config)
    model.requires_grad_(True)
    return result
