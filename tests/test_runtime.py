"""The runtime choice: ISA detection, the fallback when ONNX Runtime is missing (simulated, so
these pass without it), and ONNX Runtime copies of GONet / FloorNet against torch float32."""

import sys

import numpy as np
import pytest

from vunet_gym import FloorNet, GONet
from vunet_gym.evaluation.closed_loop import learned_runtime
from vunet_gym.models import cpu
from vunet_gym.models import runtime as rt
from vunet_gym.models.inference import bf16_supported


@pytest.mark.parametrize("cpuinfo, isa", [
    ("flags\t\t: fpu sse2 avx avx2 fma\n", "AVX2"),
    ("flags\t\t: avx2 avx512f avx512_bf16\n", "AVX-512"),
    ("flags\t\t: avx2 avx512f amx_bf16 amx_tile\n", "AMX"),
    ("Features\t: fp asimd evtstrm aes\n", "NEON"),
])
def test_isa_from_cpu_flags(monkeypatch, cpuinfo, isa):
    monkeypatch.setattr(cpu, "_cpuinfo", lambda: cpuinfo)
    assert cpu.cpu_isa() == isa


@pytest.mark.parametrize("cpuinfo, native", [
    ("flags\t\t: avx2 avx512f avx512bw avx512vl\n", False),  # AVX-512 emulates bfloat16
    ("flags\t\t: avx2 avx512f avx512_bf16\n", True),
    ("flags\t\t: avx2 avx512f amx_bf16 amx_tile\n", True),
    ("", None),  # no /proc/cpuinfo: oneDNN's word alone
])
def test_bf16_only_where_the_cpu_has_it(monkeypatch, cpuinfo, native):
    monkeypatch.setattr(cpu, "_cpuinfo", lambda: cpuinfo)
    assert cpu.native_bf16() is native
    if native is False:
        assert not bf16_supported("cpu")
        assert rt.choose_runtime("auto") == rt.Runtime("torch-fp32", "fp32")


def test_this_machine_is_described():
    assert cpu.cpu_model() and cpu.cpu_isa()
    assert rt.choose_runtime("auto") in (rt.Runtime("torch-bf16", "bf16"),
                                         rt.Runtime("torch-fp32", "fp32"))
    with pytest.raises(ValueError, match="runtime must be"):
        rt.choose_runtime("tensorrt")


def test_missing_onnxruntime_falls_back_to_torch_fp32(monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime: ImportError
    monkeypatch.setenv(rt.ENV_VAR, "onnxruntime")
    assert not rt.onnxruntime_available()
    with pytest.warns(UserWarning, match="not installed"):
        assert rt.choose_runtime() == rt.Runtime("torch-fp32", "fp32")
    with pytest.warns(UserWarning, match="not installed"):
        assert learned_runtime()["runtime"] == "torch-fp32"  # what the tables record
    gonet = GONet(width=4, precision="fp32")
    assert rt.on_runtime(gonet, rt.Runtime("torch-fp32", "fp32")) is gonet


def test_onnxruntime_copies_match_torch_fp32(one_torch_thread):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    ort = rt.Runtime("onnxruntime", "fp32")
    images = np.random.default_rng(0).integers(0, 256, (3, 128, 128, 3), dtype=np.uint8)
    gonet, floornet = GONet(width=4, precision="fp32"), FloorNet(width=4, precision="fp32")
    np.testing.assert_allclose(rt.on_runtime(gonet, ort).traversability(images),
                               gonet.traversability(images), atol=1e-5)
    np.testing.assert_allclose(rt.on_runtime(floornet, ort).floor(images), floornet.floor(images),
                               atol=1e-5)
    temporal = GONet(width=4, temporal=True, precision="fp32")
    assert rt.on_runtime(temporal, ort) is temporal  # GONet-t stays on torch
    with pytest.raises(ValueError, match="uint8"):
        rt.on_runtime(gonet, ort).traversability(images.astype(np.float32))


AMX = "flags\t\t: avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"


def test_decisions_run_in_fp32_where_the_cpu_runs_bf16_unless_asked(monkeypatch):
    """The shields' thresholds were chosen in fp32 and bf16 moves p by up to ~0.1: on a CPU
    that runs bf16 natively the default is still fp32; bf16 only when asked for by name."""
    import torch

    from vunet_gym.shields import FloorShield

    monkeypatch.setattr(cpu, "_cpuinfo", lambda: AMX)
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: True)
    monkeypatch.delenv(rt.ENV_VAR, raising=False)
    assert bf16_supported("cpu")  # the machine claims native bf16
    assert rt.choose_runtime() == rt.choose_runtime("auto") == rt.Runtime("torch-fp32", "fp32")
    assert learned_runtime()["precision"] == "fp32"
    assert not GONet(width=4)._runner.bf16 and not FloorNet(width=4)._runner.bf16
    import gymnasium as gym

    shield = FloorShield(gym.make("vunet_gym/Static-v0", buildings=[3]))  # the shipped net
    assert not shield.floornet._runner.bf16
    shield.close()
    monkeypatch.setenv(rt.ENV_VAR, "torch-bf16")
    assert rt.choose_runtime() == rt.Runtime("torch-bf16", "bf16")
    assert GONet(width=4, precision="auto")._runner.bf16  # "auto": bf16 where native, on request
