"""``vunet-gym bench data``: gs2 frames generated per second with 1 and 2 workers, for the
default (kinematic) physics and the 240 Hz dynamic reference in one run, locally or on Ray
beside the local figure."""

from __future__ import annotations

import hashlib
import os
import tempfile

from vunet_gym.datasets.generate import GenConfig, episode_path, generate
from vunet_gym.models.cpu import cpu_isa, cpu_model


def _digests(cfg: GenConfig) -> list[str]:
    """SHA-256 of each episode file of ``cfg``, in index order."""
    files = (episode_path(cfg, i) for i in range(cfg.episodes))
    return [hashlib.sha256(open(f, "rb").read()).hexdigest() for f in files if os.path.exists(f)]


def _timed(episodes: int, steps: int, seed: int, workers: int, backend: str = "local",
           physics: str = "kinematic") -> tuple[dict, list[str]]:
    """One generation of ``episodes`` gs2 episodes in a fresh folder: its summary and the
    files' digests."""
    with tempfile.TemporaryDirectory() as out:
        cfg = GenConfig("gs2", out, episodes, steps=steps, seed=seed, physics=physics)
        return generate(cfg, workers=workers, progress=False, backend=backend), _digests(cfg)


def bench_data(episodes: int = 4, steps: int = 100, backend: str = "local") -> dict[str, float]:
    """Frames per second of gs2 generation (the backend's start-up excluded), with ``cpu`` and
    ``isa``.

    ``backend`` "local": ``episodes`` episodes with 1 worker, then 2 x ``episodes`` with 2
    workers, for each physics, interleaved (keys ``frames_per_s_{1,2}`` for the default
    kinematic physics, ``dynamic_frames_per_s_{1,2}`` for the reference, and
    ``physics_speedup_{1,2}``, their ratios). "ray": the same job (2 x ``episodes`` episodes,
    default physics) with 1 and 2 workers, each locally and on a local Ray with that many CPUs
    (keys ``frames_per_s_{local,ray}_{1,2}``, ``ray_startup_s_{1,2}`` seconds,
    ``ray_vs_local_2`` and ``scaling_{local,ray}`` = 2 workers over 1, and ``identical``:
    whether all four runs wrote the same bytes)."""
    result: dict[str, float] = {"cpu": cpu_model(), "isa": cpu_isa()}
    if backend == "local":
        for workers in (1, 2):
            for physics, prefix in (("kinematic", ""), ("dynamic", "dynamic_")):
                s, _ = _timed(episodes * workers, steps, workers, workers, physics=physics)
                result[f"{prefix}frames_per_s_{workers}"] = s["frames_per_s"]
                result[f"{prefix}frames_{workers}"] = s["frames_generated"]
            result[f"physics_speedup_{workers}"] = (result[f"frames_per_s_{workers}"]
                                                    / result[f"dynamic_frames_per_s_{workers}"])
        return result
    if backend != "ray":
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    digests = []
    for workers in (1, 2):
        for name in ("local", "ray"):  # interleaved, so load from other jobs hits both alike
            s, files = _timed(2 * episodes, steps, 2, workers, name)
            result[f"frames_per_s_{name}_{workers}"] = s["frames_per_s"]
            if name == "ray":
                result[f"ray_startup_s_{workers}"] = s["startup_s"]
            digests.append(files)
    result["frames"] = s["frames_generated"]
    result["ray_vs_local_2"] = result["frames_per_s_ray_2"] / result["frames_per_s_local_2"]
    for name in ("local", "ray"):
        result[f"scaling_{name}"] = (result[f"frames_per_s_{name}_2"]
                                     / result[f"frames_per_s_{name}_1"])
    result["identical"] = all(d == digests[0] for d in digests) and len(digests[0]) > 0
    return result
