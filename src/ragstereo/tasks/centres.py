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

from ragstereo.tasks.detection import AP_KINDS, DIFFICULTIES, KITTI_HEIGHT, Object3D, box_corners, kitti_ap_table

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


DISPARITY_WEIGHT = 0.5  # the auxiliary disparity's smooth L1 (px) beside the detection loss (ours)


def training_loss(pred: torch.Tensor, batch: dict, classes: Sequence[str], maxdisp: int,
                  disparity_weight: float = DISPARITY_WEIGHT, stride: int = 3) -> torch.Tensor:
    """A detector's loss on a batch: :func:`detection_loss` of its maps (``pred``: the maps and, last, the
    disparity at 1/3, as :func:`~ragstereo.nn.detector.forward_detection` answers) against the targets the
    batch's ``objects`` and ``projection`` encode, plus ``disparity_weight`` times the smooth L1 of the
    1/3 disparity against the ground truth at the cells' centres where the batch has disparity."""
    size = tuple(batch["left"].shape[2:])
    encoded = [encode(objects, p.cpu().numpy(), size, stride, classes)
               for objects, p in zip(batch["objects"], batch["projection"])]
    targets = {k: torch.stack([e[k] for e in encoded]).to(pred.device) for k in encoded[0]}
    loss = detection_loss(pred[:, :channels(classes)], targets, classes)
    if "disparity" in batch and disparity_weight > 0:
        centre = stride // 2
        truth, valid = batch["disparity"][:, centre::stride, centre::stride], batch["valid"][:, centre::stride, centre::stride]
        h, w = min(truth.shape[1], pred.shape[2]), min(truth.shape[2], pred.shape[3])
        truth, valid, disparity = truth[:, :h, :w], valid[:, :h, :w], pred[:, -1, :h, :w]
        mask = valid & (truth > 0) & (truth < maxdisp)
        if mask.any():
            loss = loss + disparity_weight * F.smooth_l1_loss(disparity[mask], truth[mask])
    return loss


def _box_2d(obj: Object3D, projection: np.ndarray) -> tuple[float, float, float, float]:
    """The image rectangle around the projected corners of a 3D box."""
    us, vs = zip(*(project(projection, corner)[:2] for corner in box_corners(obj)))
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


class DetectionMeter:
    """Accumulates, per image, the ground-truth objects and the boxes the maps decode to, and scores them
    with KITTI's metric (:func:`~ragstereo.tasks.detection.kitti_ap_table`) for the first of ``classes``,
    the difficulties' least heights scaled to each image's height (its grid's times ``stride``: KITTI's 375
    rows keep KITTI's 40 and 25 px, a 120-row render counts cars from 12.8 and 8 px).

    ``update(maps, objects, projections)``: the network's maps (B, classes + 8 [+ 1 disparity], h, w) at
    ``stride``, each image's objects and its 3 x 4 projection. ``result()`` holds AP3D and AP-BEV (%) per
    difficulty at KITTI's overlap (``ap3d_moderate``, ...) and at the loose one (``ap3d_loose_moderate``,
    ...; 0.5 for cars) and, as every meter, ``epe`` and ``d1``: 100 - AP3D and 1 - AP-BEV / 100, loose, at
    moderate, so that lower is better there as for the other tasks. Loose, because these two drive growth's
    choices, the guard and the runs' FAE and BWT, and at the cpu preset's renders KITTI's 0.7 scores every
    network 0: 264 columns put a car 34 m away (the object sets' median) at 2.4 px of disparity, where a
    quarter-pixel error is 3.6 m of depth.
    """

    def __init__(self, classes: Sequence[str], stride: int = 3, threshold: float = 0.1, top_k: int = 50):
        self.classes, self.stride, self.threshold, self.top_k = tuple(classes), stride, threshold, top_k
        self.truth: list[list[Object3D]] = []
        self.found: list[list[Object3D]] = []
        self.heights: list[int] = []

    def update(self, maps: torch.Tensor, objects: Sequence[Sequence[Object3D]], projections) -> None:
        if len(objects) != maps.shape[0] or len(projections) != maps.shape[0]:
            raise ValueError(f"{maps.shape[0]} images of maps, {len(objects)} of objects, {len(projections)} projections")
        used = channels(self.classes)
        for image, truth, projection in zip(maps, objects, projections):
            p = np.asarray(projection, dtype=np.float64)
            self.found.append(decode(image[:used], p, self.stride, self.classes, self.top_k, self.threshold))
            self.truth.append(list(truth))
            self.heights.append(maps.shape[2] * self.stride)

    def gathered(self) -> "DetectionMeter":
        from ragstereo.core import distributed

        if not distributed.is_distributed():
            return self
        meter = DetectionMeter(self.classes, self.stride, self.threshold, self.top_k)
        meter.truth, meter.found = distributed.gather_lists(self.truth), distributed.gather_lists(self.found)
        meter.heights = distributed.gather_lists(self.heights)
        return meter

    def result(self) -> dict[str, float]:
        scale = [h / KITTI_HEIGHT for h in self.heights]
        table = kitti_ap_table(self.truth, self.found, self.classes[0], scale) if self.truth else \
            {kind: {d: math.nan for d in DIFFICULTIES} for kind in AP_KINDS}
        out = {f"ap{kind}_{d}": float(v) for kind, row in table.items() for d, v in row.items()}
        return {"epe": 100.0 - out["ap3d_loose_moderate"], "d1": 1.0 - out["apbev_loose_moderate"] / 100.0, **out,
                "images": len(self.truth), "boxes": sum(map(len, self.found))}
