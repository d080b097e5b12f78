"""The autocast context of every forward pass, and where bfloat16 is worth it."""

from __future__ import annotations

import functools
import logging
import os
from pathlib import Path

import torch

log = logging.getLogger(__name__)

BF16_FLAGS = ("avx512_bf16", "amx_bf16", "bf16")  # /proc/cpuinfo: x86 AVX512-BF16 or AMX, Arm's BF16 extension


@functools.lru_cache(maxsize=None)
def cpu_has_fast_bf16() -> bool:
    """Whether this CPU has bfloat16 instructions. Without them autocast emulates bfloat16 in software,
    30-100x slower than float32. Read from ``/proc/cpuinfo``; where that is absent (macOS, Windows),
    from torch's CPU capability (AVX512 and above count), and ``RAGSTEREO_BF16=force`` says yes."""
    if os.environ.get("RAGSTEREO_BF16") == "force":
        return True
    try:
        flags = {f for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.split(":")[0].strip() in ("flags", "Features") for f in line.split(":", 1)[1].split()}
    except OSError:
        return torch.backends.cpu.get_cpu_capability().startswith("AVX512")
    return bool(flags & set(BF16_FLAGS))


@functools.lru_cache(maxsize=None)
def _warn_no_bf16() -> None:
    log.warning("this CPU has no bfloat16 instructions: bf16 would be emulated, 30-100x slower; running in float32")


def precision(device: torch.device, bf16: bool):
    """The autocast context of a forward pass: bfloat16 on ``device`` when ``bf16``, else a no-op. On a
    CPU without bfloat16 instructions bf16 falls back to float32, with one warning per process."""
    if bf16 and device.type == "cpu" and not cpu_has_fast_bf16():
        _warn_no_bf16()
        bf16 = False
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16)
