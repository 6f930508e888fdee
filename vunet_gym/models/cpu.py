"""What CPU this is: its model name, its feature flags, the widest vector ISA the nets can use,
and whether it runs bfloat16 natively (the runtime choice and the benchmarks read these)."""

from __future__ import annotations

import platform
import re
import subprocess

NATIVE_BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16", "bf16"})
"""CPU flags of native bfloat16 arithmetic: x86 AVX512-BF16 or AMX, Arm's BF16 extension. On
AVX-512 without them (e.g. Skylake / Cascade Lake Xeons) oneDNN still accepts bfloat16 but
emulates it: there a multi-path VUNet decision took 5.7 s in bfloat16 (``bench shield``, Intel
Xeon @ 2.00GHz, AVX-512 without AVX512-BF16)."""


def _cpuinfo() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return f.read()
    except OSError:
        return ""


def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags from /proc/cpuinfo (x86 ``flags``, Arm ``Features``); empty where
    the file is missing (macOS, Windows)."""
    lines = re.findall(r"^(?:flags|Features)\s*:(.*)$", _cpuinfo(), re.MULTILINE)
    return frozenset(" ".join(lines).split())


def cpu_model() -> str:
    """The CPU's model name (lscpu, else /proc/cpuinfo, else ``platform``)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    for pattern, text in ((r"^Model name:\s*(.+)$", out), (r"^model name\s*:\s*(.+)$", _cpuinfo())):
        found = re.search(pattern, text, re.MULTILINE)
        if found:
            return found.group(1).strip()
    return platform.processor() or platform.machine()


def cpu_isa() -> str:
    """The widest vector ISA the nets can use: "AMX", "AVX-512", "AVX2", "NEON" or the
    machine's name (e.g. "x86_64" without AVX2)."""
    flags = cpu_flags()
    if {"amx_bf16", "amx_tile"} & flags:
        return "AMX"
    if "avx512f" in flags:
        return "AVX-512"
    if "avx2" in flags:
        return "AVX2"
    machine = platform.machine().lower()
    if "asimd" in flags or machine in ("arm64", "aarch64"):
        return "NEON"
    return machine


def native_bf16() -> bool | None:
    """Whether the CPU flags say bfloat16 is native (``NATIVE_BF16_FLAGS``); None where the flags
    cannot be read."""
    flags = cpu_flags()
    return bool(NATIVE_BF16_FLAGS & flags) if flags else None
