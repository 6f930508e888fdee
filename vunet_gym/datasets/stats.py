"""``vunet-gym data-stats DIR``: counts per split and kind, label balance, drivable-floor share,
twist ranges, and a montage with the floor labels overlaid."""

from __future__ import annotations

import os

import numpy as np

from vunet_gym.datasets.generate import write_manifest
from vunet_gym.datasets.readers import load_episode
from vunet_gym.envs.camera import fisheye_directions
from vunet_gym.media import strip, write_png

_LENS_PIXELS = int(fisheye_directions(128)[1].sum())  # pixels inside the 128 px lens circle


def data_stats(root: str, montage: str | None = None, samples: int = 24,
               seed: int = 0) -> dict:
    """Scan ``root`` (re-writing its manifest) and summarise it; write a montage PNG of
    ``samples`` random frames labelled with kind, split and traversability, the drivable-floor
    label tinted green."""
    if not os.path.isdir(root):
        raise FileNotFoundError(f"data folder {root!r} does not exist")
    episodes = write_manifest(root)["episodes"]
    if not episodes:
        raise ValueError(f"no episode files under {root!r}")
    rng = np.random.default_rng(seed)
    table: dict[tuple[str, str], dict] = {}
    twists, odoms, picks = [], [], []
    for i in rng.permutation(len(episodes)):
        e = episodes[i]
        ep = load_episode(os.path.join(root, e["file"]))
        row = table.setdefault((e["kind"], e["split"]), {
            "episodes": 0, "frames": 0, "traversable": 0, "floor_pixels": 0, "lens_pixels": 0,
            "collisions": 0, "falls": 0, "buildings": set()})
        row["episodes"] += 1
        row["frames"] += len(ep["images"])
        row["traversable"] += int(ep["traversable"].sum())
        row["floor_pixels"] += int(ep["floor"].sum())
        row["lens_pixels"] += len(ep["floor"]) * _LENS_PIXELS
        row["collisions"] += int(ep["collision"].any())
        row["falls"] += int(ep["fall"].any())
        row["buildings"].add(e["building"])
        twists.append(ep["twist"])
        odoms.append(ep["odom_twist"])
        if len(picks) < samples:
            t = int(rng.integers(len(ep["images"])))
            label = "go" if ep["traversable"][t] else "NO"
            picks.append((_tint(ep["images"][t], ep["floor"][t]),
                          f"{e['kind']} {e['split'][:2]} {label}"))
    twist, odom = np.concatenate(twists), np.concatenate(odoms)
    rows = [{"kind": k, "split": s, **{key: (len(v) if key == "buildings" else v)
                                       for key, v in row.items()}}
            for (k, s), row in sorted(table.items())]
    summary = {
        "rows": rows,
        "twist_min": twist.min(axis=0).tolist(), "twist_max": twist.max(axis=0).tolist(),
        "odom_min": odom.min(axis=0).tolist(), "odom_max": odom.max(axis=0).tolist(),
    }
    if montage:
        summary["montage"] = write_png(montage, strip([p[0] for p in picks], 8,
                                                      [p[1] for p in picks]))
    return summary


def _tint(image: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """``image`` (S, S, 3) uint8 with the ``floor`` (S, S) pixels blended towards green."""
    out = image.copy()
    out[floor] = (0.55 * out[floor] + np.array([0, 115, 0])).astype(np.uint8)
    return out


def format_stats(summary: dict) -> str:
    """A plain-text table of :func:`data_stats`' summary (floor %: drivable-floor pixels of
    the lens circle)."""
    lines = [f"{'kind':<11}{'split':<7}{'episodes':>9}{'frames':>8}{'go %':>7}{'floor %':>8}"
             f"{'collide':>8}{'fall':>6}{'bldgs':>6}"]
    for r in summary["rows"]:
        share = 100.0 * r["traversable"] / max(r["frames"], 1)
        floor = 100.0 * r["floor_pixels"] / max(r["lens_pixels"], 1)
        lines.append(f"{r['kind']:<11}{r['split']:<7}{r['episodes']:>9}{r['frames']:>8}"
                     f"{share:>7.1f}{floor:>8.1f}{r['collisions']:>8}{r['falls']:>6}"
                     f"{r['buildings']:>6}")
    lo, hi = summary["twist_min"], summary["twist_max"]
    olo, ohi = summary["odom_min"], summary["odom_max"]
    lines.append(f"commanded v [{lo[0]:.2f}, {hi[0]:.2f}] m/s, omega [{lo[1]:.2f}, {hi[1]:.2f}]"
                 f" rad/s; measured v [{olo[0]:.2f}, {ohi[0]:.2f}], omega [{olo[1]:.2f}, "
                 f"{ohi[1]:.2f}]")
    if "montage" in summary:
        lines.append(f"montage: {summary['montage']}")
    return "\n".join(lines)
