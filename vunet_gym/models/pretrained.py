"""User-facing VUNet, GONet and FloorNet: validated inputs, pretrained weights, fast CPU
inference.

Images at the edges are uint8 RGB (H, W, 3); inside the nets float NCHW in [-1, 1] with
``x = (u - 128) / 128`` (the authors' scaling). Twists are [v m/s, omega rad/s].

Weights are safetensors files with a JSON model card beside them (same name, ``.json``); the card
holds ``config`` (the architecture) plus whatever the trainer recorded (data, steps, time,
metrics, git commit). The package ships them in ``vunet_gym/weights/``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Generic, Literal, NamedTuple, Self, TypeVar

import numpy as np
import safetensors.torch
import torch
from torch import nn

from vunet_gym.files import atomic_path, write_text
from vunet_gym.models.dnet import DNet
from vunet_gym.models.floornet import FloorNetModel
from vunet_gym.models.gonet import GONetModel, LSTMState
from vunet_gym.models.images import to_model, to_uint8
from vunet_gym.models.inference import bf16_supported, for_inference
from vunet_gym.models.snet import SNet
from vunet_gym.models.vunet import VUNetModel
from vunet_gym.provenance import (
    shipped_weights,
)

DEFAULT_WIDTH = 8
"""Default width (the paper's is 64). One multi-path decision (5 paths x 4 steps VUNet rollout +
GONet on the 20 predictions, 128 px) measured 65-100 ms median on the 2 shared CPU cores with
bfloat16 weights, folded BatchNorm and channels_last, against 190-240 ms for float32 eager
(width 16: 110-120 vs 500-700 ms). At width 4 it still takes about 60 ms: the full-resolution
work per image (first and last layers, sampling, activations) dominates, not the width."""
GONET_WIDTH = 16
"""GONet's default width. GONet is cheap beside the rollout (+5 ms per multi-path decision at 16
against 8), and at 16 its classifier's validation MSE was 0.179 against 0.216 at 8."""
PAPER_WIDTH = 64
TRAIN_COMMANDS = {
    "vunet": "vunet-gym train snet && vunet-gym train dnet",
    "gonet": "vunet-gym train gonet",
    "gonet-t": "vunet-gym train gonet-t",
    "floornet": "vunet-gym train floornet",
    "floornet-future": "vunet-gym train floornet-future",
    "floornet-future-wide": "vunet-gym train floornet-future-wide",
}
FLOORNET_WIDTH = 16
"""FloorNet's default width."""
FLOORNET_WIDE_WIDTH = 24
"""``floornet-future-wide``'s width: the floor shield's multi-path net (chosen on validation)."""
GONET_BATCH = 64  # images per GONet forward pass in traversability()

Precision = Literal["auto", "bf16", "fp32"]
ArrayLike = np.ndarray | torch.Tensor


def _card_path(weights: Path) -> Path:
    return weights.with_suffix(".json")


def save_weights(module: nn.Module, path: str | Path, card: dict[str, Any]) -> None:
    """Write ``module``'s state as safetensors at ``path`` and ``card`` as JSON beside it,
    each atomically (temp file + rename); the weights first, so a card always has its file."""
    path = Path(path)
    state = {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}
    with atomic_path(path) as tmp:
        safetensors.torch.save_file(state, tmp)
    write_text(_card_path(path), json.dumps(card, indent=2, sort_keys=True) + "\n")


def load_card(path: Path, name: str) -> dict[str, Any]:
    """The JSON card beside weights ``path``; FileNotFoundError naming how to make them."""
    card_path = _card_path(path)
    for needed in (path, card_path):
        if not needed.is_file():
            raise FileNotFoundError(
                f"{needed} not found: {name} weights are made by "
                f"`{TRAIN_COMMANDS.get(path.stem, TRAIN_COMMANDS[name])}` "
                f"(or pass the path of a .safetensors file saved by save_pretrained)"
            )
    return json.loads(card_path.read_text())


def _resolve_precision(precision: Precision, device: torch.device) -> bool:
    if precision not in ("auto", "bf16", "fp32"):
        raise ValueError(f"precision must be 'auto', 'bf16' or 'fp32', got {precision!r}")
    return bf16_supported(device) if precision == "auto" else precision == "bf16"


class _Images(NamedTuple):
    """A validated image argument: float32 (N, 3, S, S) in [-1, 1] and what the caller gave."""

    tensor: torch.Tensor
    uint8: bool
    numpy: bool


def _images(value: Any, name: str, size: int, *, batch: bool) -> _Images:
    """Validate frames: uint8 (H, W, 3) [or (N, H, W, 3) with ``batch``], or float (N, 3, H, W)
    with ``batch`` / (3, H, W) or (1, 3, H, W) without, in [-1, 1]; H = W = ``size``."""
    shapes = ("uint8 (H, W, 3) or (N, H, W, 3), or float (N, 3, H, W) in [-1, 1]" if batch
              else "uint8 (H, W, 3), or float (3, H, W) or (1, 3, H, W) in [-1, 1]")
    expected = f"{shapes}, H = W = {size}, N >= 1, numpy or torch"
    if not isinstance(value, np.ndarray | torch.Tensor):
        raise ValueError(f"{name} must be {expected}; got {type(value).__name__}")
    is_numpy = isinstance(value, np.ndarray)
    t = torch.from_numpy(np.ascontiguousarray(value)) if is_numpy else value.detach().cpu()
    shape = tuple(t.shape)
    if t.numel() == 0:
        raise ValueError(f"{name} is empty (shape {shape}); expected {expected}")
    if t.dtype == torch.uint8:
        if shape[-3:] != (size, size, 3) or t.ndim not in ((3, 4) if batch else (3,)):
            raise ValueError(f"{name} has shape {shape}; expected {expected}")
        return _Images(to_model(t.numpy()), True, is_numpy)
    if not t.is_floating_point():
        raise ValueError(f"{name} has dtype {t.dtype}; expected {expected}")
    float_ok = t.ndim == 4 if batch else t.ndim == 3 or (t.ndim == 4 and shape[0] == 1)
    if shape[-3:] != (3, size, size) or not float_ok:
        raise ValueError(f"{name} has shape {shape}; expected {expected}")
    t = t.float()
    if not bool(torch.isfinite(t).all()) or float(t.abs().max()) > 1.0:
        raise ValueError(f"{name} has values outside [-1, 1] or NaN; expected {expected}")
    return _Images(t.reshape(-1, 3, size, size), False, is_numpy)


def _twists(value: Any, name: str, shape_desc: str, ndim: int) -> torch.Tensor:
    """Validate twists: float ``shape_desc`` [v m/s, omega rad/s], finite -> float32 tensor."""
    expected = f"{name} must be a finite float array {shape_desc} of [v m/s, omega rad/s]"
    try:
        t = torch.as_tensor(value.detach().cpu() if isinstance(value, torch.Tensor)
                            else np.asarray(value, dtype=np.float32)).float()
    except (TypeError, ValueError) as err:
        raise ValueError(f"{expected}; got {type(value).__name__}") from err
    if t.ndim != ndim or t.shape[-1] != 2 or t.numel() == 0:
        raise ValueError(f"{expected}; got shape {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{expected}; got non-finite values")
    return t


class _Runner:
    """Holds the float32 source module and its fast inference copy on a device."""

    def __init__(self, module: nn.Module, device: str | torch.device, precision: Precision):
        self.device = torch.device(device)
        self.bf16 = _resolve_precision(precision, self.device)
        self.module = module.eval()
        self.fast = for_inference(module, self.device, self.bf16)

    @contextmanager
    def running(self) -> Iterator[None]:
        with torch.inference_mode(), torch.autocast(self.device.type, torch.bfloat16,
                                                    enabled=self.bf16):
            yield

    def put(self, x: torch.Tensor) -> torch.Tensor:
        return x.to(self.device).contiguous(memory_format=torch.channels_last)


M = TypeVar("M", bound=nn.Module)


class _Pretrained(Generic[M]):
    """What VUNet and GONet share: the float32 source model, safetensors + card I/O."""

    _name: str  # weights stem and TRAIN_COMMANDS key

    def __init__(self, model: M, device: str | torch.device, precision: Precision):
        self._runner = _Runner(model, device, precision)

    @property
    def model(self) -> M:
        """The float32 source model (what ``save_pretrained`` writes)."""
        return self._runner.module

    @classmethod
    def _build(cls, config: dict[str, Any]) -> M:
        """The untrained model of a card's ``config``."""
        raise NotImplementedError

    def _config(self) -> dict[str, Any]:
        """The architecture recorded in the card."""
        raise NotImplementedError

    @classmethod
    def from_pretrained(
        cls,
        path: str | Path | None = None,
        *,
        device: str | torch.device = "cpu",
        precision: Precision = "fp32",
    ) -> Self:
        """Load safetensors weights and their JSON card (default: the shipped
        ``vunet_gym/weights/<vunet|gonet>.safetensors``); no network access."""
        path = Path(path) if path is not None else shipped_weights(cls._name)
        model = cls._build(load_card(path, cls._name)["config"])
        model.load_state_dict(safetensors.torch.load_file(path))
        return cls(model, device=device, precision=precision)

    def save_pretrained(self, path: str | Path, card: dict[str, Any]) -> None:
        """Write the weights (safetensors) at ``path`` and ``card`` plus the architecture
        (``config``) as JSON beside it, atomically."""
        save_weights(self.model, path, {**card, "config": self._config()})


class VUNet(_Pretrained[VUNetModel]):
    """Predict the images the robot would see after candidate velocity commands.

    Args:
        model: a trained ``VUNetModel`` (SNet + DNet); None builds an untrained one from
            ``width`` and ``image_size``.
        width: channels of the first layer (``DEFAULT_WIDTH``; 64 = the paper).
        image_size: image side in px (128 = the paper).
        device: torch device for inference.
        precision: "fp32" (the default: every shield threshold was chosen in float32),
            "bf16" (autocast, bfloat16 weights: faster where the device runs it natively, but
            p moves by up to ~0.1, validated for no shipped net and threshold), or "auto"
            (bf16 where the device runs it natively, else fp32).
    """

    _name = "vunet"

    def __init__(
        self,
        model: VUNetModel | None = None,
        *,
        width: int = DEFAULT_WIDTH,
        image_size: int = 128,
        device: str | torch.device = "cpu",
        precision: Precision = "fp32",
    ) -> None:
        if model is None:
            model = VUNetModel(SNet(width, image_size), DNet(width, image_size))
        self.image_size = model.snet.config["image_size"]
        super().__init__(model, device, precision)

    @classmethod
    def _build(cls, config: dict[str, Any]) -> VUNetModel:
        dnet = DNet(**config["dnet"]) if config.get("dnet") else None
        return VUNetModel(SNet(**config["snet"]), dnet)

    def _config(self) -> dict[str, Any]:
        dnet = self.model.dnet
        if dnet is not None and not isinstance(dnet, DNet):
            raise ValueError("only a learned DNet can be saved; this model's DNet is "
                             f"{type(dnet).__name__}")
        return {"snet": self.model.snet.config, "dnet": dnet.config if dnet else None}

    def rollout(
        self,
        prev: torch.Tensor,
        cur: torch.Tensor,
        prev_twist: torch.Tensor,
        twists: torch.Tensor,
    ) -> torch.Tensor:
        """Batched tensor interface, no validation: prev, cur (B, 3, S, S) in [-1, 1],
        prev_twist (B, 2), twists (B, P, K, 2) -> (B, P, K, 3, S, S) float32 on the device."""
        r = self._runner
        with r.running():
            return r.fast.rollout(r.put(prev), r.put(cur), prev_twist.to(r.device),
                                  twists.to(r.device)).float()

    def rollout_with_maps(self, prev: torch.Tensor, cur: torch.Tensor, prev_twist: torch.Tensor,
                          twists: torch.Tensor, prev_maps: torch.Tensor,
                          cur_maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`rollout` that also moves maps of frames t-1 and t as VUNet moves the frames:
        ``prev_maps``, ``cur_maps`` (B, C, S, S) (e.g. FloorNet's floor probabilities) are
        sampled along SNet's and DNet's grids and blended with DNet's masks at every step, the
        frames' own predictions dropped -> (frames (B, P, K, 3, S, S), maps (B, P, K, C, S, S))
        float32, from one rollout; other arguments as for :meth:`rollout`. A grid point outside
        the image reads 0. Needs a learned DNet or none."""
        dnet = self.model.dnet
        if dnet is not None and not isinstance(dnet, DNet):
            raise ValueError(f"maps need a learned DNet or none, not {type(dnet).__name__}")
        if prev_maps.shape != cur_maps.shape or prev_maps.shape[0] != prev.shape[0] \
                or prev_maps.shape[2:] != prev.shape[2:]:
            raise ValueError(f"maps must be (B, C, S, S) like the frames {tuple(prev.shape)}, got "
                             f"{tuple(prev_maps.shape)} and {tuple(cur_maps.shape)}")
        out = self.rollout(torch.cat((prev, prev_maps.to(prev)), 1),
                           torch.cat((cur, cur_maps.to(cur)), 1), prev_twist, twists)
        return out[:, :, :, :3], out[:, :, :, 3:]

    def predict(self, prev: ArrayLike, cur: ArrayLike, prev_twist: Any, twists: Any) -> ArrayLike:
        """Predict the frames after each step of each candidate path.

        Args:
            prev, cur: frames t-1 and t, uint8 (H, W, 3) or float (3, H, W) / (1, 3, H, W) in
                [-1, 1] (numpy or torch, both the same kind), H = W = ``image_size``.
            prev_twist: (2,) measured [v m/s, omega rad/s] between t-1 and t.
            twists: (paths, steps, 2) virtual twists, path p executes twists[p, 0], twists[p, 1]...

        Returns:
            (paths, steps, H, W, 3) uint8 if uint8 frames were given, else float32
            (paths, steps, 3, H, W) in about [-1, 1]; numpy if numpy was given, else torch (CPU).
            Element [p, k] is the predicted frame t+k+1 on path p.
        """
        size = self.image_size
        p = _images(prev, "prev", size, batch=False)
        c = _images(cur, "cur", size, batch=False)
        if (p.uint8, p.numpy) != (c.uint8, c.numpy):
            raise ValueError("prev and cur must be the same kind (both uint8 or both float, both "
                             "numpy or both torch)")
        pt = _twists(prev_twist, "prev_twist", "(2,)", 1)
        tw = _twists(twists, "twists", "(paths, steps, 2)", 3)
        out = self.rollout(p.tensor, c.tensor, pt[None], tw[None])[0].cpu()
        if c.uint8:
            images = to_uint8(out)
            return images if c.numpy else torch.from_numpy(images)
        return out.numpy() if c.numpy else out

    def move_maps(self, prev: np.ndarray, cur: np.ndarray, prev_twist: np.ndarray,
                  twists: np.ndarray, prev_map: np.ndarray, cur_map: np.ndarray) -> np.ndarray:
        """Move the maps of frames t-1 and t along each candidate path as VUNet moves the frames
        (:meth:`rollout_with_maps`; the predicted frames themselves are dropped).

        Args:
            prev, cur, prev_twist, twists: as for :meth:`predict`, the frames uint8 (S, S, 3).
            prev_map, cur_map: (S, S) float maps of frames t-1 and t (e.g. FloorNet's floor
                probabilities).

        Returns:
            (paths, steps, S, S) float32 numpy: element [p, k] is the map moved to the view
            after k + 1 steps of path p (a grid point outside the image reads 0).
        """
        size = self.image_size
        p, c = _images(prev, "prev", size, batch=False), _images(cur, "cur", size, batch=False)
        if not (p.uint8 and c.uint8 and p.numpy and c.numpy):
            raise ValueError("move_maps takes uint8 numpy frames (S, S, 3)")
        maps = []
        for name, value in (("prev_map", prev_map), ("cur_map", cur_map)):
            m = np.asarray(value)
            if m.shape != (size, size) or not np.issubdtype(m.dtype, np.floating) \
                    or not np.isfinite(m).all():
                raise ValueError(f"{name} must be a finite float map ({size}, {size}); got "
                                 f"{m.dtype} of shape {m.shape}")
            maps.append(torch.from_numpy(np.ascontiguousarray(m, np.float32))[None, None])
        pt = _twists(prev_twist, "prev_twist", "(2,)", 1)
        tw = _twists(twists, "twists", "(paths, steps, 2)", 3)
        _, moved = self.rollout_with_maps(p.tensor, c.tensor, pt[None], tw[None], *maps)
        return moved[0, :, :, 0].cpu().numpy()


class GONet(_Pretrained[GONetModel]):
    """Traversability probability of images (1 = traversable), the GONet of the paper.

    Args:
        model: a trained ``GONetModel``; None builds an untrained one from ``width``,
            ``image_size`` and ``temporal`` (GONet-t, with an LSTM over time).
        device, precision: as for ``VUNet``.
    """

    _name = "gonet"

    def __init__(
        self,
        model: GONetModel | None = None,
        *,
        width: int = GONET_WIDTH,
        image_size: int = 128,
        temporal: bool = False,
        device: str | torch.device = "cpu",
        precision: Precision = "fp32",
    ) -> None:
        if model is None:
            model = GONetModel(width, image_size, temporal=temporal)
        self.image_size = model.config["image_size"]
        self.temporal = model.temporal
        super().__init__(model, device, precision)

    @classmethod
    def _build(cls, config: dict[str, Any]) -> GONetModel:
        return GONetModel(**config)

    def _config(self) -> dict[str, Any]:
        return self.model.config

    def probabilities(
        self, images: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, LSTMState | None]:
        """Tensor interface, no validation: (N, 3, S, S) in [-1, 1] -> ((N,) float32 on the
        device, LSTM state or None). Core GONet: independent images; GONet-t: one sequence."""
        r = self._runner
        with r.running():
            if not self.temporal:
                return torch.cat([r.fast(r.put(chunk))[0].float()
                                  for chunk in images.split(GONET_BATCH)]), None
            probs, state = self._run_lstm(images[None], state)
            return probs[0], state

    def _run_lstm(self, x: torch.Tensor, state: LSTMState | None
                  ) -> tuple[torch.Tensor, LSTMState]:
        """GONet-t over B sequences x (B, T, 3, S, S) from ``state`` (None = fresh; call inside
        ``self._runner.running()``) -> ((B, T) probabilities on the device, the last state)."""
        r, probs = self._runner, []
        for t in range(x.shape[1]):
            p, state = r.fast(r.put(x[:, t]), state)
            probs.append(p.float())
        return torch.stack(probs, dim=1), state

    def traversability(
        self,
        images: ArrayLike,
        state: LSTMState | None = None,
        *,
        return_state: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, LSTMState | None]:
        """Probability that each image is traversable.

        Args:
            images: uint8 (N, H, W, 3) or (H, W, 3), or float (N, 3, H, W) in [-1, 1] (numpy or
                torch), H = W = ``image_size``.
            state: GONet-t only: the LSTM state to start from (None = fresh); the images are then
                consecutive frames of one sequence.
            return_state: also return the LSTM state after the last image (None for core GONet).

        Returns:
            (N,) float32 numpy array in [0, 1] (and the state if asked).
        """
        if state is not None and not self.temporal:
            raise ValueError("state is only used by GONet-t (temporal=True)")
        x = _images(images, "images", self.image_size, batch=True)
        probs, state = self.probabilities(x.tensor, state)
        out = probs.cpu().numpy()
        return (out, state) if return_state else out

    def sequences(
        self, images: ArrayLike, state: LSTMState | None = None
    ) -> tuple[np.ndarray, LSTMState | None]:
        """Probabilities along B independent sequences of T frames each.

        Args:
            images: uint8 (B, T, H, W, 3) or float (B, T, 3, H, W) in [-1, 1] (numpy or torch).
            state: GONet-t only: the LSTM state (h, c), each (B, 30) or (1, 30) (shared by all
                B sequences, e.g. the state after the current real frame for B predicted paths),
                to start from; None = fresh.

        Returns:
            (B, T) float32 numpy probabilities and the state after each sequence's last frame
            (each (B, 30); None for core GONet, which scores every frame on its own).
        """
        shape = tuple(images.shape) if isinstance(images, np.ndarray | torch.Tensor) else ()
        if len(shape) != 5:
            raise ValueError(f"images must be uint8 (B, T, H, W, 3) or float (B, T, 3, H, W); "
                             f"got {type(images).__name__} of shape {shape}")
        if state is not None and not self.temporal:
            raise ValueError("state is only used by GONet-t (temporal=True)")
        b, steps = shape[:2]
        x = _images(images.reshape(b * steps, *shape[2:]), "images", self.image_size,
                    batch=True).tensor.reshape(b, steps, 3, self.image_size, self.image_size)
        if not self.temporal:
            return self.probabilities(x.flatten(0, 1))[0].reshape(b, steps).cpu().numpy(), None
        if state is not None:
            state = tuple(s.expand(b, -1).contiguous() for s in state)
        with self._runner.running():
            probs, state = self._run_lstm(x, state)
        return probs.cpu().numpy(), state


class FloorNet(_Pretrained[FloorNetModel]):
    """Drivable-floor probabilities of front-lens frames (1 = floor the robot's footprint could
    occupy), a dense traversability estimator trained on the simulator's per-pixel labels.

    Args:
        model: a trained ``FloorNetModel``; None builds an untrained one from ``width`` and
            ``image_size``.
        device, precision: as for ``VUNet``.
    """

    _name = "floornet"

    def __init__(
        self,
        model: FloorNetModel | None = None,
        *,
        width: int = FLOORNET_WIDTH,
        image_size: int = 128,
        device: str | torch.device = "cpu",
        precision: Precision = "fp32",
    ) -> None:
        if model is None:
            model = FloorNetModel(width, image_size)
        self.image_size = model.config["image_size"]
        super().__init__(model, device, precision)

    @classmethod
    def _build(cls, config: dict[str, Any]) -> FloorNetModel:
        return FloorNetModel(**config)

    def _config(self) -> dict[str, Any]:
        return self.model.config

    def probabilities(self, images: torch.Tensor) -> torch.Tensor:
        """Tensor interface, no validation: (N, 3, S, S) in [-1, 1] -> (N, S, S) float32
        probabilities on the device."""
        r = self._runner
        with r.running():
            return torch.cat([torch.sigmoid(r.fast(r.put(chunk)))
                              for chunk in images.split(GONET_BATCH)])

    @property
    def steps(self) -> int:
        """Maps per frame: 1 (now), or H + 1 for the future variant (now and H periods on)."""
        return self.model.steps

    def _needs(self, frames: int, call: str) -> None:
        if self.model.frames != frames:
            other = "future(prev, cur, twist)" if frames == 1 else "floor(images)"
            raise ValueError(f"FloorNet.{call} needs a {frames}-frame FloorNet; this one takes "
                             f"{self.model.frames} frames: call {other}")

    def floor(self, images: ArrayLike) -> np.ndarray:
        """Drivable-floor probability of every pixel (a one-frame FloorNet).

        Args:
            images: uint8 (N, H, W, 3) or (H, W, 3), or float (N, 3, H, W) in [-1, 1] (numpy or
                torch), H = W = ``image_size``.

        Returns:
            (N, H, W) float32 numpy array in [0, 1].
        """
        self._needs(1, "floor")
        x = _images(images, "images", self.image_size, batch=True)
        return self.probabilities(x.tensor).cpu().numpy()

    def future(self, prev: ArrayLike, cur: ArrayLike, twist: ArrayLike) -> np.ndarray:
        """The floor now and ``steps - 1`` control periods ahead, in the current view (a
        two-frame FloorNet: ``vunet-gym train floornet-future``).

        Args:
            prev, cur: frames t-1 and t, each uint8 (N, H, W, 3) or (H, W, 3), or float
                (N, 3, H, W) in [-1, 1]; H = W = ``image_size``.
            twist: the measured twist t-1 -> t, (N, 2) or (2,) [v m/s, omega rad/s].

        Returns:
            (N, steps, H, W) float32 numpy array in [0, 1]: map k is the probability that the
            floor a pixel sees is drivable k periods from now.
        """
        self._needs(2, "future")
        a = _images(prev, "prev", self.image_size, batch=True).tensor
        b = _images(cur, "cur", self.image_size, batch=True).tensor
        tw = _twists(twist, "twist", "(N, 2) or (2,)", 1 if np.ndim(twist) == 1 else 2)
        tw = tw.reshape(-1, 2)
        if not len(a) == len(b) == len(tw):
            raise ValueError(f"prev, cur and twist hold {len(a)}, {len(b)} and {len(tw)} items; "
                             "they must match")
        r = self._runner
        with r.running():
            logits = r.fast(r.put(torch.cat((a, b), dim=1)), tw.to(r.device))
        return torch.sigmoid(logits.float()).cpu().numpy()


def decision_latency(
    vunet: VUNet, gonet: GONet, *, paths: int = 5, steps: int = 4, repeats: int = 20,
    seed: int = 0,
) -> dict[str, float]:
    """Wall time of one multi-path decision: the ``paths`` x ``steps`` VUNet rollout plus GONet
    on its ``paths * steps`` predictions, from float frames already in model range.

    Returns median and min milliseconds over ``repeats`` runs (after 3 warm-up runs).
    """
    g = torch.Generator().manual_seed(seed)
    size = vunet.image_size
    prev = torch.rand(1, 3, size, size, generator=g) * 2 - 1
    cur = torch.rand(1, 3, size, size, generator=g) * 2 - 1
    twists = torch.rand(1, paths, steps, 2, generator=g) - 0.5

    def decide() -> None:
        images = vunet.rollout(prev, cur, torch.zeros(1, 2), twists)
        gonet.probabilities(images.reshape(-1, 3, size, size))

    for _ in range(3):
        decide()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        decide()
        times.append(time.perf_counter() - start)
    return {"median_ms": 1000 * float(np.median(times)), "min_ms": 1000 * min(times)}
