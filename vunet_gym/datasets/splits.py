"""Data-set kinds and the split of a run's building pool into train / val / test (by building).

A "location" is a building seed: data sets are split by building, never by frame, so every kind
generated with the same run seed holds out the same buildings.
"""

from __future__ import annotations

import numpy as np

KINDS = ("gs2", "gs3", "gs3-moving", "ped", "close", "doorway", "onpolicy")
SPLITS = ("train", "val", "test")
POOL_SEED, POOL_SIZE = 45, 60
"""The evaluation pool: buildings ``1000 * POOL_SEED + k``, k < ``POOL_SIZE``, of a run seed no
data set, training run, validation or tuning uses (the default data sets use run seed 0)."""
TUNE_SEED = 46
"""The tuning pool: ``POOL_SIZE`` buildings of this run seed, ``1000 * TUNE_SEED + k``, which no
data set uses either: the closed loop's validation buildings, for choosing shield parameters on
as many buildings as the figures are reported on."""
CLOSED_LOOP_SEEDS = {"pool": POOL_SEED, "tune": TUNE_SEED}
EVAL_SPLITS = ("pool", "tune", "test", "val")
"""The buildings ``eval-shield --split`` drives (``evaluation.closed_loop.held_out_buildings``)."""


def building_splits(seed: int, buildings: int) -> dict[int, str]:
    """{building seed: split} for the pool of ``buildings`` buildings of run ``seed``; the
    closed-loop pools' run seeds (``CLOSED_LOOP_SEEDS``) are refused: their buildings are for
    evaluation and tuning only."""
    for split, pool_seed in CLOSED_LOOP_SEEDS.items():
        if seed == pool_seed:
            name = "evaluation" if split == "pool" else "tuning"
            raise ValueError(f"run seed {pool_seed} is the closed loop's {name} pool "
                             f"(eval-shield --split {split}): no data set may be made on its "
                             "buildings; use another seed")
    pool = 1000 * seed + np.arange(buildings)
    order = np.random.default_rng(seed).permutation(buildings)
    n_train, n_val = round(0.7 * buildings), round(0.15 * buildings)
    split = {}
    for rank, i in enumerate(order):
        split[int(pool[i])] = "train" if rank < n_train else "val" if rank < n_train + n_val \
            else "test"
    return split


def split_buildings(split: str, seed: int = 0, buildings: int = 40) -> list[int]:
    """The sorted building seeds of ``split`` ("train", "val" or "test") in the pool of
    :func:`building_splits` (default: the default data sets' seed 0 and 40 buildings), or of
    the closed loop's evaluation pool for "pool" and tuning pool for "tune"
    (``CLOSED_LOOP_SEEDS``; ``seed`` and ``buildings`` unused)."""
    if split in CLOSED_LOOP_SEEDS:
        first = 1000 * CLOSED_LOOP_SEEDS[split]
        return list(range(first, first + POOL_SIZE))
    if split not in SPLITS:
        raise ValueError(f"split must be one of {(*SPLITS, *CLOSED_LOOP_SEEDS)}, got {split!r}")
    return sorted(b for b, s in building_splits(seed, buildings).items() if s == split)
