"""Data-set kinds and the split of a run's building pool into train / val / test (by building).

A "location" is a building seed: data sets are split by building, never by frame, so every kind
generated with the same run seed holds out the same buildings.
"""

from __future__ import annotations

import numpy as np

KINDS = ("gs2", "gs3", "gs3-moving", "ped", "close", "doorway")
SPLITS = ("train", "val", "test")
POOL_SEED, POOL_SIZE = 45, 60
"""The evaluation pool: buildings ``1000 * POOL_SEED + k``, k < ``POOL_SIZE``, of a run seed no
data set, training run, validation or tuning uses (the data sets use run seeds 0-2)."""


def building_splits(seed: int, buildings: int) -> dict[int, str]:
    """{building seed: split} for the pool of ``buildings`` buildings of run ``seed``; the
    evaluation pool's run seed ``POOL_SEED`` is refused (its buildings are for evaluation only)."""
    if seed == POOL_SEED:
        raise ValueError(f"run seed {POOL_SEED} is the evaluation pool's (eval-shield --split "
                         "pool): no data set may be made on its buildings; use another seed")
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
    the evaluation pool for "pool" (:data:`POOL_SEED`; ``seed`` and ``buildings`` unused)."""
    if split == "pool":
        return list(range(1000 * POOL_SEED, 1000 * POOL_SEED + POOL_SIZE))
    if split not in SPLITS:
        raise ValueError(f"split must be one of {(*SPLITS, 'pool')}, got {split!r}")
    return sorted(b for b, s in building_splits(seed, buildings).items() if s == split)
