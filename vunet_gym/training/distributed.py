"""Data-parallel training with torch.distributed, under ``torchrun``.

``torchrun --nproc-per-node N $(which vunet-gym) train NAME ...`` starts N processes (ranks);
:func:`session` joins them into one process group (gloo on CPU, NCCL on the local GPU where
CUDA exists) and the training loops' hooks make every stage data-parallel:

- ``batch_size`` stays the *global* batch (a checkpoint's settings do not depend on the world
  size, so a run resumes at another one); each rank takes ``batch_size / N`` windows of it:
  :class:`EpochShardSampler` cuts the epoch's permutation, drawn from the same seeded epoch
  generator as a single process's, so the N shards of step s together are a single process's
  batch s;
- rank 0's parameters and buffers are broadcast when a stage starts, and before every optimiser
  step the gradients are averaged over the ranks in one flat all-reduce
  (:func:`synchronise`). This is DistributedDataParallel's arithmetic (averaged gradients,
  identical parameters on every rank) done at the optimiser instead of by the DDP wrapper,
  because the stages call their modules' methods (``encode``, ``decode``, ``raw``) and run
  several backward passes per step (GAN stages), which the wrapper's forward-armed hooks do
  not see;
- rank 0 alone validates (its value is broadcast, so every rank takes the same best-epoch and
  early-stopping decisions), logs to TensorBoard, shows progress and writes checkpoints and
  weights.

Per-example random draws (flips, twist noise) come from the same epoch generator on every rank,
so they differ from a single process's draws; BatchNorm statistics are per rank (rank 0's are
kept). A stage's step must call each optimiser's ``step`` on every rank alike (a step that
skips a batch on one rank only would stall the others). Without torchrun (no ``WORLD_SIZE``
in the environment) nothing changes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import Dataset, DistributedSampler


def world_size() -> int:
    """Ranks in the process group (1 without one)."""
    return dist.get_world_size() if dist.is_initialized() else 1


def is_main() -> bool:
    """Whether this process is rank 0 (True without a process group)."""
    return not dist.is_initialized() or dist.get_rank() == 0


def device() -> str:
    """Where this rank trains: ``cuda:LOCAL_RANK`` in an NCCL group, else ``cpu``."""
    if dist.is_initialized() and dist.get_backend() == "nccl":
        return f"cuda:{os.environ.get('LOCAL_RANK', '0')}"
    return "cpu"


@contextmanager
def session() -> Iterator[None]:
    """Join torchrun's process group for the body (nothing without torchrun's environment)."""
    if "WORLD_SIZE" not in os.environ or dist.is_initialized():
        yield
        return
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    if backend == "nccl":
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    dist.init_process_group(backend)
    try:
        yield
    finally:
        dist.destroy_process_group()


def local_batch(batch_size: int) -> int:
    """This rank's share of the global ``batch_size``; ValueError unless it divides evenly."""
    n = world_size()
    if batch_size % n:
        raise ValueError(f"--batch-size {batch_size} must be a multiple of the {n} torchrun "
                         "processes (each takes an equal share of the global batch)")
    return batch_size // n


class EpochShardSampler(DistributedSampler):
    """This rank's indices of a ``torch.randperm(len(data), generator=generator)`` permutation
    (RandomSampler's draw), padded by wrapping to a multiple of the world size as
    DistributedSampler pads, then every ``world_size``-th from ``rank``."""

    def __init__(self, data: Dataset, generator: torch.Generator) -> None:
        super().__init__(data, shuffle=True, drop_last=False)
        self.generator = generator

    def __iter__(self) -> Iterator[int]:
        order = torch.randperm(len(self.dataset), generator=self.generator).tolist()
        order = (order * math.ceil(self.total_size / len(order)))[:self.total_size]
        return iter(order[self.rank:self.total_size:self.num_replicas])


def _flat_all_reduce_mean(tensors: list[torch.Tensor]) -> None:
    """Replace each tensor by its mean over the ranks, in one all-reduce."""
    flat = torch.cat([t.reshape(-1) for t in tensors])
    dist.all_reduce(flat)
    flat /= world_size()
    for t, part in zip(tensors, flat.split([t.numel() for t in tensors]), strict=True):
        t.copy_(part.view_as(t))


def _average_gradients(optimizer: torch.optim.Optimizer, *_: Any) -> None:
    grads = [p.grad for group in optimizer.param_groups for p in group["params"]
             if p.grad is not None]
    if grads:
        _flat_all_reduce_mean(grads)


def synchronise(modules: dict[str, nn.Module],
                optimizers: dict[str, torch.optim.Optimizer]) -> list[Any]:
    """Broadcast rank 0's parameters and buffers into ``modules`` and make every optimiser
    average its gradients over the ranks before it steps; returns the hooks' handles (remove
    them when the stage ends). Nothing with one rank."""
    if world_size() == 1:
        return []
    for module in modules.values():
        for tensor in module.state_dict().values():
            dist.broadcast(tensor, 0)
    return [o.register_step_pre_hook(_average_gradients) for o in optimizers.values()]


def main_value(value_on_main: Any) -> float:
    """Rank 0's float on every rank: ``value_on_main()`` is called on rank 0 only."""
    value = torch.tensor([float(value_on_main()) if is_main() else 0.0], dtype=torch.float64,
                         device=device())
    if world_size() > 1:
        dist.broadcast(value, 0)
    return float(value)



class NoWriter:
    """A TensorBoard SummaryWriter that writes nothing (ranks other than 0)."""

    def add_scalar(self, *_: Any, **__: Any) -> None:
        pass

    def close(self) -> None:
        pass
