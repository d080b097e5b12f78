"""Distillation of a frozen network's disparities (iCaRL, learning without forgetting in Expert Gate).

The teacher normalises each batch by the batch's own statistics, as the student does in training,
and records nothing. A teacher in eval mode would normalise by the running statistics of the
scenes it learnt, which on a new scene's images give other (and worse) disparities than the same
weights do with the batch's statistics: the distillation would then start above zero with
identical weights and pull the student towards those domain-shifted outputs. Measured: on the
self-supervised cpu benchmark the eval-mode teacher made iCaRL's step-0 distillation 1.2 px
(smooth L1) and its final error 6.0 px against fine-tuning's 2.4 px.
"""

from __future__ import annotations

import copy
from typing import Callable

import torch
import torch.nn.functional as F


def frozen_teacher(net: torch.nn.Module) -> torch.nn.Module:
    """A frozen copy of ``net`` whose BatchNorm layers use each batch's statistics and keep their
    running statistics unchanged."""
    teacher = copy.deepcopy(net).requires_grad_(False).train()
    for module in teacher.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.track_running_stats = False  # in train mode: batch statistics, buffers untouched
    return teacher


def distillation_loss(teacher: torch.nn.Module, weight: float) -> Callable[[dict, torch.Tensor], torch.Tensor]:
    """``extra_loss(batch, pred)``: ``weight`` x smooth L1 between ``pred`` and the teacher's disparities
    on the same batch; zero while the student's weights are the teacher's."""

    def loss(batch: dict, pred: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            target = teacher(batch["left"], batch["right"])
        return weight * F.smooth_l1_loss(pred, target)

    return loss
