"""The detection head of a stereo 3D detector built from the stereo network's cells (the paper's
section 7.2, YOLOStereo3D-lite): the left view's features at 1/3 and the disparity the Matching Net
answers at 1/3 go in; per cell of the 1/3 grid, ``len(classes)`` centre logits and the 8
regressions of :mod:`ragstereo.tasks.centres` come out (the maps :func:`~ragstereo.tasks.centres.decode`
reads and :func:`~ragstereo.tasks.centres.detection_loss` trains).

The disparity enters as a map of its own, scaled by the network's range, so that the head sees
depth as the stereo match found it; the 3D position is then regressed per object (log depth), as
in CenterNet-style monocular heads, with the stereo evidence one input channel away. Like the
paper's per-task heads, a continual run gives every scene a head of its own.
"""

from __future__ import annotations

import math
from typing import Mapping

import torch
import torch.nn as nn
import torch.nn.functional as F

from ragstereo.nn.network import NetConfig, match_scores, pad_to_stride
from ragstereo.nn.ops import ConvBNReLU
from ragstereo.tasks.centres import REGRESSIONS

PRIOR = 0.1  # the centre probability the head starts at everywhere (CenterNet's -2.19 logit)


def coarse_disparity(score: torch.Tensor) -> torch.Tensor:
    """(B, 1, D, h, w) matching scores at 1/3 -> (B, h, w) disparity in px of the full-size image: the
    expectation under a softmax over the D levels, each level 3 px apart."""
    with torch.autocast(score.device.type, enabled=False):
        prob = F.softmax(score[:, 0].float(), dim=1)
        levels = torch.arange(score.shape[2], device=score.device, dtype=prob.dtype).view(1, -1, 1, 1)
        return 3.0 * (prob * levels).sum(1)


class DetectionHead(nn.Module):
    """Features (B, c_features, h, w) and disparity (B, h, w) px -> (B, classes + 8, h, w) maps."""

    def __init__(self, c_features: int, classes: int, maxdisp: int, width: int = 32):
        super().__init__()
        if classes < 1:
            raise ValueError(f"a detection head needs at least one class, got {classes}")
        self.classes, self.maxdisp = classes, maxdisp
        self.fuse = nn.Sequential(ConvBNReLU(c_features + 1, width, 2), ConvBNReLU(width, width, 2))
        self.out = nn.Conv2d(width, classes + REGRESSIONS, 1)
        nn.init.zeros_(self.out.bias)
        with torch.no_grad():
            self.out.bias[:classes] = math.log(PRIOR / (1 - PRIOR))

    def forward(self, features: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
        if features.shape[0] != disparity.shape[0] or features.shape[2:] != disparity.shape[1:]:
            raise ValueError(f"features {tuple(features.shape)} and disparity {tuple(disparity.shape)} "
                             "must share batch and grid")
        x = torch.cat([features, (disparity / self.maxdisp)[:, None].to(features.dtype)], dim=1)
        return self.out(self.fuse(x))


def forward_detection(units: Mapping[str, nn.Module], config: NetConfig, left: torch.Tensor,
                      right: torch.Tensor) -> torch.Tensor:
    """The detector's maps of the pair (B, 3, H, W each): (B, classes + 8 + 1, h, w) over the 1/3 grid
    (h, w = H, W over 3, rounded up): the detection head's centre logits and regressions
    (:mod:`ragstereo.tasks.centres`) and, last, the disparity (px) the Matching Net answers at 1/3,
    which the head reads too. One tensor, so that everything that carries a prediction carries this."""
    h, w = -(-left.shape[2] // 3), -(-left.shape[3] // 3)
    features, score = match_scores(units, config, pad_to_stride(torch.cat([left, right], 0), config.stride))
    disparity = coarse_disparity(score)
    maps = units["detection_head"](features, disparity)
    return torch.cat([maps.float(), disparity[:, None]], dim=1)[:, :, :h, :w]
