"""Keep the memory of freed tensors in the process, so that the next tensor of its size does not fault it in anew.

glibc's ``malloc`` hands a block of more than its mmap threshold (at most 32 MiB on 64-bit, adapted upwards as
blocks are freed) straight to the kernel and returns it on ``free``; the next allocation of that size maps fresh
pages, and the kernel zeroes every one on first touch. A forward pass on a KITTI-sized frame (375 x 1242) makes
cost volumes and 3D activations of about 40 MiB and more, above any threshold, so each pass took 320,000-330,000
minor page faults (1.3 GiB of pages zeroed) against 5,000 with this setting, and 1.75-1.80 against 1.03-1.47 s on
2 cores (docs/results.md, "Page faults on a large frame"). At the training crops the adaptive threshold settles
within a few steps and nothing changes. :func:`keep_freed_memory` turns mmap off for ``malloc`` and keeps up to
``TRIM_THRESHOLD`` of freed memory at the heap's top. :func:`ragstereo.load_model` and :func:`ragstereo.stream`
call it, and so do the inference commands (``predict`` on either engine, ``stream``, ``evaluate``); the training
commands leave ``malloc`` as it is. It changes no result, only where the memory comes from; the process's resident
size stays near its peak between passes. ``RAGSTEREO_MALLOC=default`` leaves ``malloc`` as it is.
"""

from __future__ import annotations

import ctypes
import os

M_TRIM_THRESHOLD = -1  # mallopt's parameters, from glibc's malloc.h
M_MMAP_MAX = -4
TRIM_THRESHOLD = 1 << 30  # freed memory kept at the heap's top before it is given back (1 GiB)
OPT_OUT = "RAGSTEREO_MALLOC"


def glibc() -> bool:
    """Whether this process runs on glibc (the one C library whose ``mallopt`` is set here)."""
    try:
        return bool(os.confstr("CS_GNU_LIBC_VERSION"))
    except (AttributeError, ValueError, OSError):  # not a POSIX system, or no such name: not glibc
        return False


def keep_freed_memory() -> bool:
    """Set glibc's ``malloc`` to serve large tensors from the heap and keep freed ones there (see the module);
    True where it did, False on another C library or with ``RAGSTEREO_MALLOC=default``. Idempotent."""
    if os.environ.get(OPT_OUT, "").lower() == "default" or not glibc():
        return False
    mallopt = ctypes.CDLL(None).mallopt
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
