"""``vunet-gym bench data``: gs2 frames generated per second with 1 and 2 workers."""

from __future__ import annotations

import tempfile

from vunet_gym.datasets.generate import GenConfig, generate


def bench_data(episodes: int = 4, steps: int = 100) -> dict[str, float]:
    """Generate ``episodes`` default gs2 episodes with 1 worker, then 2 x ``episodes`` with 2
    workers (fresh folders), and report frames per second of each."""
    result: dict[str, float] = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            cfg = GenConfig("gs2", out, episodes * workers, steps=steps, seed=workers)
            s = generate(cfg, workers=workers, progress=False)
            result[f"frames_per_s_{workers}"] = s["frames_per_s"]
            result[f"frames_{workers}"] = s["frames_generated"]
    return result
