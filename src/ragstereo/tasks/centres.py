"""3D boxes as dense maps at the network's resolution, and back: the targets, the loss and the
decoding of a centre-based detection head (the CenterNet / SMOKE family, the head a stereo detector
built from cells can put beside its disparity).

A head answers, per cell of the ``stride``-times smaller grid, ``len(classes)`` centre logits and 8
regression channels: the sub-cell offset of the projected 3D centre (2), log depth (1), log height,
width and length (3) and the heading as (sin, cos) of ``rotation_y`` (2). An object is drawn at the
cell its projected 3D centre falls in: a Gaussian peak of 1 on its class's heat map (sigma a sixth
of its 2D box's smaller side, in cells, at least half a cell) and its regression targets there.
Decoding keeps the peaks that are the largest of their 3 x 3 neighbourhood, and puts each back in 3D
through the left camera's projection P2.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ragstereo.tasks.detection import Object3D

REGRESSIONS = 8  # offset (2), log depth (1), log dimensions (3), sin and cos of the heading (2)
MIN_DEPTH = 0.5  # m: nearer centres are not drawn


def channels(classes: Sequence[str]) -> int:
    """The head's output channels for ``classes``."""
    return len(classes) + REGRESSIONS


def project(projection: np.ndarray, point: Sequence[float]) -> tuple[float, float, float]:
    """(u, v, depth) of a camera-frame point through the 3 x 4 ``projection``."""
    u, v, w = np.asarray(projection, dtype=np.float64) @ np.array([*point, 1.0])
    return u / w, v / w, w


def back_project(projection: np.ndarray, u: float, v: float, depth: float) -> tuple[float, float, float]:
    """The camera-frame point at ``depth`` (the projection's third coordinate) seen at pixel (u, v)."""
    p = np.asarray(projection, dtype=np.float64)
    # [f 0 cx tx; 0 f cy ty; 0 0 1 tz] (x, y, z, 1) = depth (u, v, 1)
    z = depth - p[2, 3]
    x = (u * depth - p[0, 2] * z - p[0, 3]) / p[0, 0]
    y = (v * depth - p[1, 2] * z - p[1, 3]) / p[1, 1]
    return float(x), float(y), float(z)


def encode(objects: Sequence[Object3D], projection: np.ndarray, size: tuple[int, int], stride: int,
           classes: Sequence[str]) -> dict[str, torch.Tensor]:
    """The target maps of one image (``size`` = (H, W) px): ``heat`` (C, h, w), ``regression`` (8, h, w) and
    ``mask`` (h, w), true at the cells that hold an object's targets (h, w = H, W over ``stride``, rounded up)."""
    h, w = -(-size[0] // stride), -(-size[1] // stride)
    heat = torch.zeros(len(classes), h, w)
    regression = torch.zeros(REGRESSIONS, h, w)
    mask = torch.zeros(h, w, dtype=torch.bool)
    rows, cols = torch.arange(h, dtype=torch.float32)[:, None], torch.arange(w, dtype=torch.float32)[None, :]
    for obj in objects:
        if obj.cls not in classes:
            continue
        height, width, length = obj.dimensions
        x, y, z = obj.location
        u, v, depth = project(projection, (x, y - height / 2, z))
        if depth < MIN_DEPTH or not (0 <= u < size[1] and 0 <= v < size[0]):
            continue
        cu, cv = u / stride, v / stride
        iu, iv = int(cu), int(cv)
        left, top, right, bottom = obj.bbox
        sigma = max(0.5, min(right - left, bottom - top) / stride / 6)
        peak = torch.exp(-((cols - iu) ** 2 + (rows - iv) ** 2) / (2 * sigma ** 2))
        k = classes.index(obj.cls)
        heat[k] = torch.maximum(heat[k], peak)
        regression[:, iv, iu] = torch.tensor([cu - iu, cv - iv, math.log(depth), math.log(height), math.log(width),
                                              math.log(length), math.sin(obj.rotation_y), math.cos(obj.rotation_y)])
        mask[iv, iu] = True
    return {"heat": heat, "regression": regression, "mask": mask}


def focal_loss(logits: torch.Tensor, heat: torch.Tensor, alpha: float = 2.0, beta: float = 4.0) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss of centre ``logits`` against Gaussian ``heat`` maps, per peak."""
    p = torch.sigmoid(logits.float()).clamp(1e-4, 1 - 1e-4)
    peaks = heat >= 1.0
    positive = -((1 - p) ** alpha) * torch.log(p) * peaks
    negative = -((1 - heat) ** beta) * (p ** alpha) * torch.log(1 - p) * ~peaks
    return (positive.sum() + negative.sum()) / peaks.sum().clamp(min=1)


def detection_loss(maps: torch.Tensor, targets: dict[str, torch.Tensor], classes: Sequence[str],
                   regression_weight: float = 1.0) -> torch.Tensor:
    """The head's loss on a batch: the focal loss on its centre logits plus the L1 of its regressions at
    the objects' cells (``targets``: :func:`encode`'s maps, stacked over the batch)."""
    c = len(classes)
    if maps.shape[1] != channels(classes):
        raise ValueError(f"a head for {c} classes answers {channels(classes)} channels, got {maps.shape[1]}")
    mask = targets["mask"]
    heat_loss = focal_loss(maps[:, :c], targets["heat"])
    picked = maps[:, c:].float().permute(0, 2, 3, 1)[mask]
    wanted = targets["regression"].permute(0, 2, 3, 1)[mask]
    box_loss = F.l1_loss(picked, wanted, reduction="sum") / mask.sum().clamp(min=1) if mask.any() else \
        maps.sum() * 0.0
    return heat_loss + regression_weight * box_loss


def _box_2d(obj: Object3D, projection: np.ndarray) -> tuple[float, float, float, float]:
    """The image rectangle around the projected corners of a 3D box."""
    height, width, length = obj.dimensions
    x, y, z = obj.location
    c, s = math.cos(obj.rotation_y), math.sin(obj.rotation_y)
    points = []
    for du in (-length / 2, length / 2):
        for dv in (-width / 2, width / 2):
            for dy in (0.0, -height):
                points.append(project(projection, (x + c * du + s * dv, y + dy, z - s * du + c * dv))[:2])
    us, vs = zip(*points)
    return min(us), min(vs), max(us), max(vs)


def decode(maps: torch.Tensor, projection: np.ndarray, stride: int, classes: Sequence[str],
           top_k: int = 50, threshold: float = 0.3) -> list[Object3D]:
    """The boxes one image's head ``maps`` (C + 8, h, w) hold: at most ``top_k`` local maxima of the
    centre probabilities at ``threshold`` or above, each placed in 3D, most confident first."""
    c = len(classes)
    prob = torch.sigmoid(maps[:c].float())
    peaks = prob * (F.max_pool2d(prob[None], 3, stride=1, padding=1)[0] == prob)
    scores, index = peaks.flatten().topk(min(top_k, peaks.numel()))
    regression = maps[c:].float()
    h, w = prob.shape[1:]
    found = []
    for score, flat in zip(scores.tolist(), index.tolist()):
        if score < threshold:
            break
        k, cell = divmod(flat, h * w)
        iv, iu = divmod(cell, w)
        du, dv, log_depth, log_h, log_w, log_l, sin, cos = regression[:, iv, iu].tolist()
        height, width, length = math.exp(log_h), math.exp(log_w), math.exp(log_l)
        x, y, z = back_project(projection, (iu + du) * stride, (iv + dv) * stride, math.exp(log_depth))
        heading = math.atan2(sin, cos)
        box = Object3D(classes[k], 0.0, 0, math.remainder(heading - math.atan2(x, z), 2 * math.pi),
                       (0.0, 0.0, 0.0, 0.0), (height, width, length), (x, y + height / 2, z), heading, score)
        found.append(Object3D(**{**box.__dict__, "bbox": _box_2d(box, projection)}))
    return found
