"""Which runtime runs the shields' nets on this machine, and which CPU that is.

Runtimes:

- ``torch-fp32`` (the default on every CPU): torch eager, BatchNorm folded, channels_last,
  float32. Every shield threshold (``p_min``, ``p_creep``) was chosen in float32.
- ``torch-bf16``: the same with bfloat16 weights under autocast
  (:func:`vunet_gym.models.inference.for_inference`), where the CPU runs bfloat16 natively
  (AVX512-BF16 or AMX): 2-4x float32 there, but p moves by up to ~0.1 against float32, which
  can flip a decision at a threshold chosen in float32. No shipped net and threshold is
  validated in bfloat16, so it runs only when asked for (``VUNET_GYM_RUNTIME=torch-bf16``).
- ``onnxruntime``: GONet and FloorNet exported to ONNX and run by ONNX Runtime (the optional
  ``fast`` extra), float32; VUNet's rollout stays on torch (its SNet sizes its decoder batch
  from ``twist.shape`` arithmetic, which the TorchScript exporter cannot trace). Only when
  asked for (``VUNET_GYM_RUNTIME=onnxruntime``): on an AVX2-only AMD EPYC (2 shared cores,
  128 px, medians of 12 interleaved calls, load average 3-5) it is no faster on one thread:
  VUNet's 8 x 4 rollout 502 ms on torch (folded, channels_last) against 806 ms on ORT 1.32
  (with SNet patched to export), GONet on 33 frames 149 / 139 ms, FloorNet 112 / 117 ms. On two
  threads of those busy cores ORT comes out ahead (1587 / 1260, 715 / 318, 581 / 323 ms:
  torch's OpenMP threads wait for each other), but both are far slower than on one thread:
  there the remedy is one thread, not ORT. Asked for but not installed, ORT falls back to
  ``torch-fp32`` with a warning.

``vunet-gym bench shield`` prints a machine's own figures for the runtime it is given.
"""

from __future__ import annotations

import importlib
import io
import os
import warnings
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from vunet_gym.models.images import to_model
from vunet_gym.models.inference import bf16_supported, for_inference

RUNTIMES = ("torch-bf16", "onnxruntime", "torch-fp32")
ENV_VAR = "VUNET_GYM_RUNTIME"
"""Environment variable that overrides the choice: "auto" (default: ``torch-fp32``) or one of
``RUNTIMES``."""
OPSET = 17


class Runtime(NamedTuple):
    """A runtime (one of ``RUNTIMES``) and the precision its nets run at ("bf16" or "fp32")."""

    name: str
    precision: str


def onnxruntime_available() -> bool:
    """Whether ``onnxruntime`` and ``onnx`` import (``pip install -e ".[fast]"``)."""
    try:
        importlib.import_module("onnxruntime")
        importlib.import_module("onnx")
    except ImportError:
        return False
    return True


def choose_runtime(requested: str | None = None) -> Runtime:
    """The runtime to run the nets with (module docstring): ``requested`` (None = the
    ``VUNET_GYM_RUNTIME`` environment variable, default "auto" = ``torch-fp32`` on every CPU)
    if it runs here, else ``torch-fp32`` (a warning says so). ValueError for an unknown name."""
    requested = requested or os.environ.get(ENV_VAR, "auto")
    if requested not in ("auto", *RUNTIMES):
        raise ValueError(f"runtime must be 'auto' or one of {RUNTIMES} (also via {ENV_VAR}), "
                         f"got {requested!r}")
    if requested == "onnxruntime":
        if onnxruntime_available():
            return Runtime("onnxruntime", "fp32")
        warnings.warn("onnxruntime asked for, but it is not installed (pip install -e "
                      "\".[fast]\"): torch-fp32", stacklevel=2)
    if requested == "torch-bf16":
        if bf16_supported("cpu"):
            return Runtime("torch-bf16", "bf16")
        warnings.warn("torch-bf16 asked for, but this CPU has no native bfloat16: torch-fp32",
                      stacklevel=2)
    return Runtime("torch-fp32", "fp32")


class OnnxNet:
    """A float32 module exported to ONNX and run by ONNX Runtime on the CPU, as many intra-op
    threads as torch uses. Call with float32 (N, 3, S, S) in [-1, 1] -> its first output,
    numpy float32 (N, ...)."""

    def __init__(self, module: nn.Module, image_size: int) -> None:
        ort = importlib.import_module("onnxruntime")
        example = torch.zeros(1, 3, image_size, image_size)
        buffer = io.BytesIO()
        with warnings.catch_warnings():  # the torch.export-based exporter needs onnxscript too
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(module.eval(), (example,), buffer, opset_version=OPSET,
                              dynamo=False, input_names=["images"],
                              dynamic_axes={"images": {0: "n"}})
        options = ort.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(buffer.getvalue(), options,
                                            providers=["CPUExecutionProvider"])

    def __call__(self, x: torch.Tensor | np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x.numpy() if isinstance(x, torch.Tensor) else x, np.float32)
        return self.session.run(None, {"images": x})[0]


class _First(nn.Module):
    """A module's first output (GONet returns (p, state))."""

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.module = module

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.module(x)[0]


class _Sigmoid(nn.Module):
    """A module's logits as probabilities (FloorNet)."""

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.module = module

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.module(x))


def _frames(images: np.ndarray, size: int) -> np.ndarray:
    images = np.asarray(images)
    if images.dtype != np.uint8 or images.shape[-3:] != (size, size, 3) \
            or images.ndim not in (3, 4):
        raise ValueError(f"images must be uint8 (N, {size}, {size}, 3) or ({size}, {size}, 3), "
                         f"got {images.dtype} {images.shape}")
    return to_model(images).numpy()


class OnnxGONet:
    """GONet on ONNX Runtime, for the shield (``TraversabilityEstimator``); core GONet only."""

    temporal = False

    def __init__(self, gonet) -> None:
        if gonet.temporal:
            raise ValueError("OnnxGONet runs core GONet only (GONet-t stays on torch)")
        self.image_size = gonet.image_size
        self.net = OnnxNet(_First(for_inference(gonet.model, "cpu", False)), self.image_size)

    def traversability(self, images: np.ndarray) -> np.ndarray:
        """uint8 (N, S, S, 3) -> (N,) float32 probabilities in [0, 1]."""
        return self.net(_frames(images, self.image_size)).reshape(-1)


class OnnxFloorNet:
    """A one-frame FloorNet on ONNX Runtime, for the shield (``FloorEstimator``)."""

    def __init__(self, floornet) -> None:
        self.image_size = floornet.image_size
        self.net = OnnxNet(_Sigmoid(for_inference(floornet.model, "cpu", False)),
                           self.image_size)

    def floor(self, images: np.ndarray) -> np.ndarray:
        """uint8 (N, S, S, 3) -> (N, S, S) float32 drivable-floor probabilities."""
        return self.net(_frames(images, self.image_size))


def on_runtime(net, runtime: Runtime):
    """``net`` (a ``GONet`` or ``FloorNet`` loaded at ``runtime.precision``) as the shield calls
    it on ``runtime``: an ONNX Runtime copy of core GONet or a one-frame FloorNet for
    "onnxruntime", else ``net`` itself (also GONet-t and multi-frame FloorNets)."""
    if runtime.name != "onnxruntime" or getattr(net, "temporal", False) \
            or getattr(net.model, "frames", 1) != 1:
        return net
    return OnnxGONet(net) if hasattr(net, "traversability") else OnnxFloorNet(net)
