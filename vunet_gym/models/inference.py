"""Fast inference copies of the nets: BatchNorm folded into its layer, channels_last, and
optionally bfloat16 weights (run them under ``torch.autocast(device, torch.bfloat16)``).

On 2 CPU cores with AMX (native bfloat16) this is 2-4 times faster than float32 eager (see
``vunet_gym.models.pretrained.DEFAULT_WIDTH``); the shields still decide in float32 unless
bfloat16 is asked for (``vunet_gym.models.runtime``). Numerics against float32 (width 8, SNet
trained briefly): one VUNet step differs by 0.005 mean / 0.07 max in [-1, 1] units (about 0.6 /
9 uint8 levels, the max at sharp edges, where a sampling point moves by a fraction of a pixel),
four rolled-out steps by 0.008 / 0.19; GONet's features by at most 2% of their range. Folding
alone (float32) changes outputs by < 1e-4."""

from __future__ import annotations

import copy

import torch
from torch import nn

from vunet_gym.models.cpu import native_bf16

_FOLDABLE = (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)
_BATCHNORM = (nn.BatchNorm1d, nn.BatchNorm2d)


@torch.no_grad()
def _fold(layer: nn.Module, bn: nn.Module) -> None:
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    out_dim = 1 if isinstance(layer, nn.ConvTranspose2d) else 0
    shape = [1] * layer.weight.ndim
    shape[out_dim] = -1
    layer.weight.mul_(scale.reshape(shape))
    bias = layer.bias if layer.bias is not None else torch.zeros_like(bn.running_mean)
    layer.bias = nn.Parameter((bias - bn.running_mean) * scale + bn.bias)


def fold_batchnorm(module: nn.Module) -> nn.Module:
    """Fold every eval-mode BatchNorm into the conv/deconv/linear registered just before it.

    Relies on the convention of this package's modules: a BatchNorm is registered right after the
    layer it normalises (CBR: conv, bn; Sequential(conv, bn); Generator: l0, bn0). In place.
    """
    for parent in module.modules():
        children = list(parent.named_children())
        for (_, layer), (bn_name, bn) in zip(children[:-1], children[1:], strict=True):
            if isinstance(layer, _FOLDABLE) and isinstance(bn, _BATCHNORM):
                _fold(layer, bn)
                setattr(parent, bn_name, nn.Identity())
    return module


def bf16_supported(device: torch.device | str) -> bool:
    """Whether bfloat16 convolutions are native on ``device`` (CPU: oneDNN takes bfloat16 and the
    flags say AVX512-BF16, AMX or Arm BF16, :func:`~vunet_gym.models.cpu.native_bf16`; oneDNN
    alone also says yes on AVX-512 CPUs that only emulate it)."""
    if torch.device(device).type == "cpu":
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported()) and native_bf16() is not False
    return torch.device(device).type == "cuda" and torch.cuda.is_bf16_supported()


def for_inference(module: nn.Module, device: torch.device | str, bf16: bool) -> nn.Module:
    """An eval-mode copy on ``device`` with BatchNorm folded, channels_last and, with ``bf16``,
    bfloat16 conv/deconv/linear weights, except in the submodules named in the module's
    ``float32_submodules`` (those that run outside autocast). Autocast would cast the float32
    weights to bfloat16 on every call, so casting them once gives the same outputs, faster. The
    original is left untouched."""
    fast = fold_batchnorm(copy.deepcopy(module).eval())
    fast = fast.to(device=device, memory_format=torch.channels_last)
    if bf16:
        keep = set(getattr(fast, "float32_submodules", ()))
        for name, m in fast.named_modules():
            if isinstance(m, _FOLDABLE) and name.split(".")[0] not in keep:
                m.to(torch.bfloat16)
    return fast
