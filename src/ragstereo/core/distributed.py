"""torch.distributed plumbing: one process per device under ``torchrun``; a no-op otherwise.

Conventions every training phase follows: the same seed on every rank (so sampled genotypes and
growth decisions, which depend only on the seed and on validation results that every rank
computes from the same gathered metrics, agree everywhere); each rank takes its share of every
global batch; gradients are averaged by DistributedDataParallel; evaluation shards the records
and gathers the per-image metrics; only rank 0 writes files or shows progress bars.
"""

from __future__ import annotations

import os
from typing import Sequence

import torch
import torch.distributed as dist

from ragstereo.core.launch import launch_environment


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def rank() -> int:
    return dist.get_rank() if is_distributed() else 0


def world_size() -> int:
    return dist.get_world_size() if is_distributed() else 1


def is_main() -> bool:
    return rank() == 0


JOIN_TIMEOUT = 120  # seconds to wait for the other ranks to join (RAGSTEREO_JOIN_TIMEOUT overrides)


def init_from_environment(device_name: str = "auto") -> torch.device | None:
    """Join the process group ``torchrun`` describes (``WORLD_SIZE`` > 1); returns this rank's
    device, or None when not launched distributed. gloo on CPU, NCCL on CUDA. The wait for the other
    ranks is bounded (``JOIN_TIMEOUT``); a launch that never completes ends in a RuntimeError."""
    from datetime import timedelta

    if launch_environment()["WORLD_SIZE"] <= 1:
        return None
    use_cuda = device_name != "cpu" and torch.cuda.is_available()
    if not dist.is_initialized():
        timeout = float(os.environ.get("RAGSTEREO_JOIN_TIMEOUT", JOIN_TIMEOUT))
        try:
            dist.init_process_group("nccl" if use_cuda else "gloo", timeout=timedelta(seconds=timeout))
        except (RuntimeError, ValueError, dist.DistStoreError) as exc:
            raise RuntimeError(f"could not join the {os.environ.get('WORLD_SIZE')} processes that WORLD_SIZE and "
                               f"MASTER_ADDR describe within {timeout:.0f} s ({str(exc).splitlines()[0]}); unset "
                               "them to run in one process") from None
    if use_cuda:
        local = launch_environment()["LOCAL_RANK"]
        torch.cuda.set_device(local)
        return torch.device("cuda", local)
    return torch.device("cpu")


def barrier() -> None:
    if is_distributed():
        dist.barrier()


def shard(items: Sequence) -> list:
    """This rank's share of ``items`` (every world_size-th, from its rank)."""
    return list(items)[rank()::world_size()]


def gather_lists(values: list) -> list:
    """Concatenate every rank's list (rank order)."""
    if not is_distributed():
        return list(values)
    parts: list = [None] * world_size()
    dist.all_gather_object(parts, list(values))
    return [v for part in parts for v in part]


def wrap(module: torch.nn.Module, device: torch.device) -> torch.nn.Module:
    """DistributedDataParallel around ``module`` when distributed (identity otherwise).

    Unused parameters are expected (a sampled supernet or growth path runs part of the model),
    so ``find_unused_parameters`` is on. On CUDA BatchNorm is synchronised across ranks; PyTorch's
    SyncBatchNorm has no CPU kernel, so on CPU each rank normalises with its own share of the batch.
    """
    if not is_distributed():
        return module
    if not any(p.requires_grad for p in module.parameters()):
        return module
    ids = None
    if device.type == "cuda":
        torch.nn.SyncBatchNorm.convert_sync_batchnorm(module)  # replaces the BatchNorm children in place
        ids = [device.index]
    return torch.nn.parallel.DistributedDataParallel(module, device_ids=ids, find_unused_parameters=True)


def broadcast_state(module: torch.nn.Module) -> None:
    """Rank 0's parameters and buffers to every rank (BatchNorm statistics drift per rank in the
    last training step; routers fitted on every rank are made bit-identical)."""
    if not is_distributed():
        return
    with torch.no_grad():
        for t in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(t.data, 0)
