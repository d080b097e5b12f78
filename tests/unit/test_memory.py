"""keep_freed_memory: a large block freed and asked for again costs no fresh pages, and it can be turned off."""

import json
import os
import subprocess
import sys

import pytest

from ragstereo.core.memory import glibc

pytestmark = pytest.mark.skipif(not glibc(), reason="mallopt is set on glibc only")

# allocate, touch and free a 64 MiB block five times (above glibc's largest mmap threshold, as a KITTI frame's
# cost volume is); print the minor page faults of the last four and what keep_freed_memory answered
# (malloc itself, as PyTorch's CPU allocator calls it: numpy would ask the kernel for huge pages)
PROBE = """
import ctypes, json, resource, sys
from ragstereo.core.memory import keep_freed_memory
kept = keep_freed_memory() if sys.argv[1] == "keep" else None
if sys.argv[1] == "load_model":  # what a Python caller does before predicting
    import ragstereo
    ragstereo.load_model("pretrained")
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes, libc.free.argtypes = ctypes.c_void_p, (ctypes.c_size_t,), (ctypes.c_void_p,)
faults = []
for _ in range(5):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc(64 << 20)
    ctypes.memset(block, 1, 64 << 20)
    libc.free(block)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(json.dumps({"kept": kept, "faults": sum(faults[1:])}))
"""


def _probe(mode: str, **env) -> dict:
    done = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True,
                          env={**os.environ, **env})
    return json.loads(done.stdout)


def test_a_freed_large_block_is_served_again_without_fresh_pages():
    plain, kept = _probe("plain"), _probe("keep")
    assert kept["kept"] is True
    assert plain["faults"] > 4 * 10_000  # 16,384 pages a block, mapped anew each time
    assert kept["faults"] < 100


def test_the_environment_opts_out():
    out = _probe("keep", RAGSTEREO_MALLOC="default")
    assert out["kept"] is False and out["faults"] > 4 * 10_000


def test_load_model_sets_it_and_importing_ragstereo_does_not():
    assert _probe("load_model")["faults"] < 100
    assert _probe("import")["faults"] > 4 * 10_000  # PROBE imports ragstereo.core.memory and nothing more
