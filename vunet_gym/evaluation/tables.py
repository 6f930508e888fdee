"""``vunet-gym evaluate``: the paper's Tables I and II, future traversability and Fig. 5.

All on the held-out (test) buildings of the generated data sets, with the weights in the weights
folder (default: the shipped ones). Conventions:

- View synthesis (L1 / SSIM per :mod:`vunet_gym.evaluation.metrics`): every frame t+1 of the
  test episodes predicted from frames t-1, t, the measured twist t-1 -> t and the commanded
  twist t -> t+1.
- Traversability accuracy (as the paper): a balanced set of targets (200 traversable + 200
  untraversable frames, the latter just before a collision or fall where possible,
  :func:`vunet_gym.datasets.balanced_targets`); each target is predicted from the two frames
  before it with the commanded twist, GONet scores the prediction, p > 0.5 means traversable.
  The crossing set (``ped``) has few untraversable frames, so its per-class count is what it has.
- k steps ahead: the target predicted from frames t-k-1, t-k and the k commanded twists between.
- Kinect: the depth threshold (fit on the validation split) applied to the current depth image.
- GONet-t (when ``gonet-t.safetensors`` is in the weights folder): the same targets scored at
  frame t after the LSTM ran over frames t-5 .. t from a fresh state.
- FloorNet (when ``floornet.safetensors`` is there): the same targets scored by FloorNet's map
  of the frame (real, or VUNet's k-step prediction, or its maps of the real frames t-k-1, t-k
  moved along VUNet's grids: :meth:`VUNet.rollout_with_maps`) over the one-bit label's own
  footprint (:func:`vunet_gym.models.footprint.label_mask`); and the per-step IoU of the
  future floor maps each way (:mod:`vunet_gym.evaluation.floor_maps`).
- Floor geometry: the target frame t's label footprint placed by geometry in frame t - k's view
  (the rectangle ahead of the pose the k commanded twists reach) and scored on FloorNet's map of
  frame t - k (one-frame), or on the two-frame FloorNets' maps of k periods ahead (future:
  ``floornet-future``, early warning's net; future-wide: ``floornet-future-wide``, multi-path's;
  each when its weights are there, also at the floor shield's multi-path threshold
  ``FLOOR_P_MIN``); k = 0 is the real frame itself.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from vunet_gym import files
from vunet_gym.datasets.readers import balanced_targets, episode_files, load_episode
from vunet_gym.evaluation.floor_maps import WAYS as IOU_WAYS
from vunet_gym.evaluation.floor_maps import future_map_iou
from vunet_gym.evaluation.metrics import l1, ssim
from vunet_gym.media import strip, write_png
from vunet_gym.models import DepthThresholdClassifier, OpticalFlowExtrapolation, VUNetModel
from vunet_gym.models.footprint import footprint_scores, label_mask, pose_after_twists
from vunet_gym.models.images import to_float, to_uint8
from vunet_gym.models.pretrained import FloorNet, GONet, VUNet
from vunet_gym.provenance import WEIGHTS_DIR
from vunet_gym.shields.floor_shield import FLOOR_P_MIN
from vunet_gym.training.recipes import weights_file

# Table II rows: (label, SNet weights, DNet: None | "of" | the DNet family name)
TABLE2 = [
    ("(b) ED", "ed", None), ("(c) ED+GAN", "ed+gan", None), ("(d) U-net", "unet", None),
    ("(e) U-net+GAN", "unet+gan", None), ("(f) ED+S", "snet", None),
    ("(g) U-net+S", "unet+s", None), ("(h) U-net+S + OF", "unet+s", "of"),
    ("(i) U-net+S + ED+S+M", "unet+s", "dnet-ed+s+m"),
    ("(j) U-net+S + U-net+S+M", "unet+s", "dnet"), ("(k) ED+S + OF", "snet", "of"),
    ("(l) ED+S + ED+S+M", "snet", "dnet-ed+s+m"), ("(m) ED+S + U-net+S+M (VUNet)", "snet", "dnet"),
]
# Table I: DNet variants on fixed-robot data (behind the ED+S SNet, which is ~identity there)
TABLE1 = [("OF", "of"), ("ED+S", "dnet-ed+s"), ("U-net+S", "dnet-unet+s"),
          ("ED+S+M", "dnet-ed+s+m"), ("U-net+S+M", "dnet")]
_BATCH = 32
SYNTHESIS_SETS = ("gs2", "gs3", "gs3-moving", "ped")


@dataclass
class Targets:
    """Frames to predict and their inputs: ``images`` (N, k+2, H, W, 3) uint8 = frames
    t-k-1 .. t, ``prev_twist`` (N, 2) measured t-k-1 -> t-k, ``twists`` (N, k, 2) commanded
    t-k .. t-1 -> t, ``labels`` (N,) traversable at t, ``depth`` (N, h, w) at t-1 or None."""

    images: np.ndarray
    prev_twist: np.ndarray
    twists: np.ndarray
    labels: np.ndarray
    depth: np.ndarray | None


def _targets(episodes: list[dict], picks: list[tuple[int, int]], k: int) -> Targets:
    images = np.stack([episodes[e]["images"][t - k - 1:t + 1] for e, t in picks])
    prev_twist = np.stack([episodes[e]["odom_twist"][t - k - 1] for e, t in picks])
    twists = np.stack([episodes[e]["twist"][t - k:t] for e, t in picks])
    labels = np.array([episodes[e]["traversable"][t] for e, t in picks])
    depth = None
    if all("depth" in ep for ep in episodes):
        depth = np.stack([episodes[e]["depth"][t - 1] for e, t in picks]).astype(np.float32)
    return Targets(images, prev_twist.astype(np.float32), twists.astype(np.float32), labels,
                   depth)


def _episodes(root: str, kinds: list[str], split: str) -> list[dict]:
    paths = episode_files(root, kinds, split)
    if not paths:
        raise ValueError(f"no {kinds} episodes in split {split!r} under {root!r}")
    eps = []
    for path in paths:
        try:
            eps.append(load_episode(path, depth=True))
        except OSError:
            eps.append(load_episode(path))
    return eps


def all_windows(episodes: list[dict]) -> Targets:
    """One-step targets: every frame t >= 2 of every episode."""
    return _targets(episodes, [(e, t) for e, ep in enumerate(episodes)
                               for t in range(2, len(ep["images"]))], k=1)


FUTURE_WAYS = {"future": "floornet-future", "future-wide": "floornet-future-wide"}
"""The two-frame FloorNets' rows of the geometry table and their weights file stems (early
warning's and multi-path's nets: ``FLOOR_WEIGHTS``)."""


class Models:
    """The weights of every row, loaded once from ``weights_dir``."""

    def __init__(self, weights_dir: Path = WEIGHTS_DIR) -> None:
        self.dir = Path(weights_dir)
        self._cache: dict[str, VUNet] = {}
        self.gonet = GONet.from_pretrained(self.dir / "gonet.safetensors")
        gonet_t = self.dir / "gonet-t.safetensors"
        self.gonet_t = GONet.from_pretrained(gonet_t) if gonet_t.is_file() else None
        floornet = self.dir / "floornet.safetensors"
        self.floornet = FloorNet.from_pretrained(floornet) if floornet.is_file() else None
        self.futures = {way: FloorNet.from_pretrained(self.dir / f"{stem}.safetensors")
                        for way, stem in FUTURE_WAYS.items()
                        if (self.dir / f"{stem}.safetensors").is_file()}

    def floor_traversability(self, images: np.ndarray) -> np.ndarray:
        """(N,) FloorNet's score of the one-bit label's footprint in uint8 frames (N, S, S, 3)."""
        return label_scores(self.floornet.floor(images))

    def geometric_scores(self, targets: Targets, k: int) -> dict[str, np.ndarray]:
        """(N,) scores of the label's footprint at frame t seen from frame t - k, by geometry:
        the rectangle ahead of the pose the k commanded twists reach, placed in frame t - k's
        view, on the one-frame FloorNet's map of frame t - k (``"one-frame"``) and on the
        two-frame FloorNets' maps of k periods ahead (``FUTURE_WAYS``); each if its weights are
        there. ``targets`` are :func:`_targets` of ``k``."""
        masks = np.stack([label_mask(pose=tuple(pose_after_twists(tw))) for tw in targets.twists])
        now = targets.images[:, 1]  # frame t - k (images hold t-k-1 .. t)
        maps = {}
        if self.floornet is not None:
            maps["one-frame"] = self.floornet.floor(now)
        for way, net in self.futures.items():
            maps[way] = net.future(targets.images[:, 0], now, targets.prev_twist)[:, k]
        return {name: footprint_scores(m[:, None], masks)[:, 0] for name, m in maps.items()}

    def _file(self, name: str) -> VUNet:
        if name not in self._cache:
            self._cache[name] = VUNet.from_pretrained(weights_file(name, self.dir))
        return self._cache[name]

    def predictor(self, snet: str, dnet: str | None) -> VUNet:
        """The VUNet of a row: SNet from file ``snet``, DNet from file ``dnet``, OF or none."""
        s = self._file(snet).model.snet
        d = None if dnet is None else OpticalFlowExtrapolation() if dnet == "of" \
            else self._file(dnet).model.dnet
        return VUNet(VUNetModel(s, d))


def predict(model: VUNet, targets: Targets) -> np.ndarray:
    """(N, k, H, W, 3) uint8 predictions of frames t-k+1 .. t."""
    out = []
    for i in range(0, len(targets.images), _BATCH):
        sl = slice(i, i + _BATCH)
        frames = to_float(targets.images[sl])  # (B, k+2, 3, H, W)
        pred = model.rollout(frames[:, 0], frames[:, 1], torch.from_numpy(targets.prev_twist[sl]),
                             torch.from_numpy(targets.twists[sl])[:, None])
        out.append(to_uint8(pred[:, 0].cpu()))
    return np.concatenate(out)


def label_scores(maps: np.ndarray) -> np.ndarray:
    """(N,) score of the one-bit label's footprint on floor maps (N, S, S)."""
    return footprint_scores(maps[:, None], np.broadcast_to(label_mask(), maps.shape))[:, 0]


def predict_with_floor_maps(model: VUNet, floornet: FloorNet,
                            targets: Targets) -> tuple[np.ndarray, np.ndarray]:
    """From one rollout: (N, H, W, 3) uint8 predictions of frame t, and (N, H, W) FloorNet's
    maps of the real frames t-k-1 and t-k moved along ``model``'s grids and masks to frame t
    (:meth:`VUNet.rollout_with_maps`)."""
    frames, maps = [], []
    for i in range(0, len(targets.images), _BATCH):
        sl = slice(i, i + _BATCH)
        pair = to_float(targets.images[sl][:, :2])  # (B, 2, 3, H, W): frames t-k-1, t-k
        prev, cur = pair[:, 0], pair[:, 1]
        pred, moved = model.rollout_with_maps(prev, cur, torch.from_numpy(targets.prev_twist[sl]),
                                              torch.from_numpy(targets.twists[sl])[:, None],
                                              floornet.probabilities(prev)[:, None],
                                              floornet.probabilities(cur)[:, None])
        frames.append(to_uint8(pred[:, 0, -1].cpu()))
        maps.append(moved[:, 0, -1, 0].cpu().numpy())
    return np.concatenate(frames), np.concatenate(maps)


def _synthesis(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    return {"l1": float(np.mean(l1(pred, truth))), "ssim": float(np.mean(ssim(pred, truth)))}


def _accuracy(p: np.ndarray, labels: np.ndarray, p_min: float = 0.5) -> float:
    return float(np.mean((p > p_min) == labels))


def evaluate(root: str, out: str, weights_dir: Path = WEIGHTS_DIR, per_class: int = 200,
             seed: int = 0, progress: bool = True, synthesis: bool = True) -> dict:
    """Compute every table and the figure; writes ``out/tables.md``, ``out/tables.json``,
    ``out/fig5_static.png`` and ``out/fig5_dynamic.png``. Returns the JSON dict. Without
    ``synthesis``, only the traversability rows (GONet, GONet-t, FloorNet, the k-step table and
    the floor maps' IoU): Tables I and II and the figures are skipped."""
    os.makedirs(out, exist_ok=True)
    models = Models(weights_dir)
    synth = {kind: all_windows(_episodes(root, [kind], "test")) for kind in SYNTHESIS_SETS}
    trav_eps = {"gs2+gs3": _episodes(root, ["gs2", "gs3"], "test"),
                "ped": _episodes(root, ["ped"], "test")}
    trav, geometry = {}, {}  # geometry: the same targets with k = 0 (the real frame) too
    for name, eps in trav_eps.items():
        n = min(per_class, *_class_counts(eps))
        if n > 0:
            picks, _ = balanced_targets(eps, n, min_t=5, seed=seed)
            trav[name] = {k: _targets(eps, picks, k) for k in (1, 2, 3, 4)}
            geometry[name] = {0: _targets(eps, picks, 0), **trav[name]}
    results: dict = {"table1": {}, "table2": {}, "future": {}, "gonet_real": {},
                     "gonet_t_real": {}, "floornet_real": {}, "floornet_future": {},
                     "floornet_grid": {},
                     "floor_map_iou": {}, "floor_geometry": {}, "counts": {
        "synthesis_frames": {k: len(v.labels) for k, v in synth.items()},
        "traversability_targets": {k: len(trav[k][1].labels) if k in trav else 0
                                   for k in trav_eps}}}

    # GONet on the real frames, and the Kinect row
    for name, by_k in trav.items():
        t = by_k[1]
        results["gonet_real"][name] = _accuracy(models.gonet.traversability(t.images[:, -1]),
                                                t.labels)
        if models.gonet_t is not None:  # frames t-5 .. t through the LSTM from a fresh state
            p, _ = models.gonet_t.sequences(by_k[4].images)
            results["gonet_t_real"][name] = _accuracy(p[:, -1], t.labels)
        if models.floornet is not None:
            results["floornet_real"][name] = _accuracy(
                models.floor_traversability(t.images[:, -1]), t.labels)
    kinect = _kinect(root, models, trav, seed)
    rows = [("(a) Kinect", None, None)] + (TABLE2 if synthesis else [])
    for label, snet, dnet in tqdm(rows, desc="Table II", disable=not progress):
        if snet is None:
            results["table2"][label] = kinect
            continue
        model = models.predictor(snet, dnet)
        row = {kind: _synthesis(predict(model, t)[:, -1], t.images[:, -1])
               for kind, t in synth.items()}
        for name, by_k in trav.items():
            p = models.gonet.traversability(predict(model, by_k[1])[:, -1])
            row[f"acc_{name}"] = _accuracy(p, by_k[1].labels)
        results["table2"][label] = row
    for label, dnet in tqdm(TABLE1 if synthesis else [], desc="Table I", disable=not progress):
        gs3 = synth["gs3"]
        pred = predict(models.predictor("snet", dnet), gs3)[:, -1]
        results["table1"][label] = _synthesis(pred, gs3.images[:, -1])
    vunet = models.predictor("snet", "dnet")
    for name, by_k in trav.items():
        rows_k, frames, grid_maps = {}, {}, {}
        for k, t in by_k.items():  # frame t, k steps ahead
            if models.floornet is None:
                frames[k] = predict(vunet, t)[:, -1]
            else:
                frames[k], grid_maps[k] = predict_with_floor_maps(vunet, models.floornet, t)
        for k, t in by_k.items():
            p = models.gonet.traversability(frames[k])
            missed = float(np.mean(p[~t.labels] > 0.7)) if (~t.labels).any() else float("nan")
            rows_k[k] = {"accuracy": _accuracy(p, t.labels), "missed_untraversable_p07": missed}
        results["future"][name] = rows_k
        if models.floornet is not None:
            results["floornet_future"][name] = {
                k: _accuracy(models.floor_traversability(frames[k]), t.labels)
                for k, t in by_k.items()}
            results["floornet_grid"][name] = {
                k: _accuracy(label_scores(grid_maps[k]), t.labels) for k, t in by_k.items()}
    p_shield = FLOOR_P_MIN["multipath"]
    for name, by_k in geometry.items():
        for k, t in by_k.items():
            for way, p in models.geometric_scores(t, k).items():
                rows = {way: 0.5} | ({f"{way} (p > {p_shield:g})": p_shield}
                                     if way in FUTURE_WAYS else {})
                for row, p_min in rows.items():
                    results["floor_geometry"].setdefault(row, {}).setdefault(name, {})[k] = \
                        _accuracy(p, t.labels, p_min)
    if models.floornet is not None:
        for name, kinds in (("gs2", ("gs2",)), ("people", ("gs3-moving", "ped"))):
            results["floor_map_iou"][name] = future_map_iou(
                root, vunet, models.floornet, kinds, models.futures.get("future"),
                progress=progress)
    if synthesis:
        _figures(models, synth, out)
    files.write_json(os.path.join(out, "tables.json"), results)
    files.write_text(os.path.join(out, "tables.md"), format_tables(results))
    return results


def _class_counts(episodes: list[dict], min_t: int = 5) -> tuple[int, int]:
    """(traversable, untraversable) frames from ``min_t`` on."""
    labels = np.concatenate([ep["traversable"][min_t:] for ep in episodes])
    return int(labels.sum()), int((~labels).sum())


def _kinect(root: str, models: Models, trav: dict, seed: int) -> dict:
    """The depth-threshold row, its threshold fit on the validation split; NaN without depth."""
    val_eps = _episodes(root, ["gs2", "gs3", "ped"], "val")
    if not all("depth" in ep for ep in val_eps) or any(t[1].depth is None for t in trav.values()):
        return {"note": "no depth in the data set: generate with --depth --splits val,test"}
    picks, labels = balanced_targets(val_eps, min(200, *_class_counts(val_eps)), min_t=5,
                                     seed=seed)
    val = _targets(val_eps, picks, 1)
    clf = DepthThresholdClassifier()
    row = {"threshold_m": clf.fit(val.depth, val.labels)}
    for name, by_k in trav.items():
        row[f"acc_{name}"] = float(np.mean(clf.predict(by_k[1].depth) == by_k[1].labels))
    return row


def _figures(models: Models, synth: dict[str, Targets], out: str, rows: int = 3) -> None:
    """Fig. 5-like grids: previous, current, ground truth, then each method's prediction, with
    GONet's probability under each; static (gs2) and dynamic (gs3-moving) scenes."""
    for scene, kind in (("static", "gs2"), ("dynamic", "gs3-moving")):
        t = synth[kind]
        change = np.abs(t.images[:, -1].astype(int) - t.images[:, -2]).mean(axis=(1, 2, 3))
        idx = np.argsort(change)[::-1][:: max(1, len(change) // (4 * rows))][:rows]
        sub = Targets(t.images[idx], t.prev_twist[idx], t.twists[idx], t.labels[idx], None)
        columns = [("previous", sub.images[:, 0]), ("current", sub.images[:, 1]),
                   ("GT", sub.images[:, 2])]
        for label, snet, dnet in TABLE2:
            pred = predict(models.predictor(snet, dnet), sub)[:, 0]
            columns.append((label.split(" ", 1)[1], pred))
        tiles, labels = [], []
        for r in range(rows):
            for name, imgs in columns:
                tiles.append(imgs[r])
                p = float(models.gonet.traversability(imgs[r][None])[0])
                labels.append(f"{name[:14]} p={p:.2f}")
        grid = strip([cv2.resize(x, (128, 128)) for x in tiles], len(columns), labels)
        write_png(os.path.join(out, f"fig5_{scene}.png"), grid)


def format_tables(results: dict) -> str:
    """Markdown for the JSON of :func:`evaluate`."""
    lines = [] if not results["table1"] else [
             "### Table I: DNet variants, fixed robot among people (gs3 test), L1 / SSIM", "",
             "| | " + " | ".join(results["table1"]) + " |",
             "|---|" + "---|" * len(results["table1"]),
             "| L1 | " + " | ".join(f"{v['l1']:.3f}" for v in results["table1"].values()) + " |",
             "| SSIM | " + " | ".join(f"{v['ssim']:.3f}" for v in results["table1"].values())
             + " |", ""]
    lines += ["### Table II: view synthesis (L1 / SSIM) and future traversability accuracy", "",
             "| model | gs2 static | gs3 people, fixed robot | gs3-moving people + robot "
             "| ped crossing | acc. gs2+gs3 | acc. ped |", "|---|---|---|---|---|---|---|"]
    for label, row in results["table2"].items():
        cells = [f"{row[k]['l1']:.3f} / {row[k]['ssim']:.3f}" if k in row else "-"
                 for k in SYNTHESIS_SETS]
        accs = [f"{row[k]:.3f}" if k in row else "-" for k in ("acc_gs2+gs3", "acc_ped")]
        lines.append(f"| {label} | " + " | ".join(cells + accs) + " |")
    lines += ["", "### Future traversability with VUNet + GONet, k steps ahead", "",
              "| set | k=1 | k=2 | k=3 | k=4 | missed untraversable at p_min 0.7 (k=1..4) |",
              "|---|---|---|---|---|---|"]
    for name, by_k in results["future"].items():
        acc = [f"{by_k[k]['accuracy']:.3f}" for k in sorted(by_k)]
        miss = ", ".join(f"{by_k[k]['missed_untraversable_p07']:.3f}" for k in sorted(by_k))
        lines.append(f"| {name} | " + " | ".join(acc) + f" | {miss} |")
    lines += ["", "GONet on the actual frames: " + ", ".join(
        f"{k} {v:.3f}" for k, v in results["gonet_real"].items())]
    if results.get("gonet_t_real"):
        lines += ["", "GONet-t on the actual frames (frames t-5 .. t, fresh LSTM state): "
                  + ", ".join(f"{k} {v:.3f}" for k, v in results["gonet_t_real"].items())]
    if results.get("floornet_real"):
        lines += ["", "### FloorNet: the label's footprint on its floor map (same picks)", "",
                  "| set | future maps | real frames | k=1 | k=2 | k=3 | k=4 |",
                  "|---|---|---|---|---|---|---|"]
        ways = (("floornet_future", "FloorNet on VUNet's frames"),
                ("floornet_grid", "FloorNet's real maps on VUNet's grids"))
        for name, real in results["floornet_real"].items():
            for key, way in ways:
                by_k = results.get(key, {}).get(name)
                if by_k:
                    lines.append(f"| {name} | {way} | {real:.3f} | " + " | ".join(
                        f"{by_k[k]:.3f}" for k in sorted(by_k, key=int)) + " |")
        lines += ["", "### Future floor maps: IoU against the true future labels", "",
                  "| set | frames | way | k=0 (real) | k=1 | k=2 | k=3 | k=4 |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, r in results["floor_map_iou"].items():
            for way in (w for w in IOU_WAYS if w in r):
                lines.append(f"| {name} | {r['frames']} | {way} | {r['real']:.3f} | "
                             + " | ".join(f"{x:.3f}" for x in r[way]) + " |")
        lines += ["", "vunet: FloorNet on VUNet's frames; grid: FloorNet's maps of the real frames "
                  "moved along VUNet's grids and masks; warp: the real map reprojected, a static "
                  "world; future: FloorNet-future, in frame t's view against the label of t + k "
                  "reprojected there (only pixels t + k sees). k = 0 is the one-frame FloorNet "
                  "on the real frame in every row."]
    if results.get("floor_geometry"):
        lines += ["", "### Floor maps of the frame k steps before, the label's footprint placed "
                  "by geometry (same picks)", "",
                  "| map | set | k=0 | k=1 | k=2 | k=3 | k=4 |", "|---|---|---|---|---|---|---|"]
        for way, by_name in results["floor_geometry"].items():
            for name, by_k in by_name.items():
                lines.append(f"| {way} | {name} | "
                             + " | ".join(f"{by_k[k]:.3f}" for k in sorted(by_k)) + " |")
    lines += ["", "Counts: " + json.dumps(results["counts"])]
    kin = results["table2"].get("(a) Kinect", {})
    if "threshold_m" in kin:
        lines.append(f"Kinect threshold (fit on validation): {kin['threshold_m']:.2f} m")
    return "\n".join(lines) + "\n"
