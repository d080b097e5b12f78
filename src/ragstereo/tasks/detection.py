"""KITTI's 3D object metric: rotated-box IoU in the bird's-eye view and in 3D, the easy / moderate /
hard difficulties, and average precision at 40 recall points (AP3D, AP-BEV).

Boxes are in KITTI's camera frame: x right, y down, z forward, metres; ``location`` is the centre of
the box's bottom face, ``dimensions`` (height, width, length), ``rotation_y`` the heading about the y
axis (0: the length along x).

Matching: per image, in order of falling score, each detection takes the unmatched ground-truth box
of highest overlap at or above the class's threshold (0.7 for cars, 0.5 for pedestrians and
cyclists), a counted box before an ignored one. This is the greedy matching of COCO and most
re-implementations; KITTI's C++ code matches once per score threshold and can differ on crowded
images. A detection on an ignored box (another difficulty, a neighbouring class such as a van for
cars) is neither a true nor a false positive, and an unmatched detection whose 2D box is shorter than
the difficulty's minimum height is not a false positive. Precision is interpolated (the highest
precision at any recall at least r) at r = 1/40, 2/40, ..., 1 and averaged: KITTI's R40 rule (2019),
where the original averaged 11 points from r = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

# KITTI's difficulties: the least 2D box height (px, in KITTI's images of KITTI_HEIGHT rows), the most
# occlusion level, the most truncation. Images of another height scale the least height with it.
DIFFICULTIES = {"easy": (40.0, 0, 0.15), "moderate": (25.0, 1, 0.30), "hard": (25.0, 2, 0.50)}
KITTI_HEIGHT = 375
IOU_THRESHOLDS = {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5}
# The looser overlaps stereo detection papers report beside KITTI's (its devkit's second table): where
# depth errors of a metre are the norm (small, far or low-resolution objects), AP at 0.7 is zero for every
# method and ranks nothing.
LOOSE_IOU_THRESHOLDS = {"Car": 0.5, "Pedestrian": 0.25, "Cyclist": 0.25}
AP_KINDS = {"3d": ("3d", IOU_THRESHOLDS), "bev": ("bev", IOU_THRESHOLDS),
            "3d_loose": ("3d", LOOSE_IOU_THRESHOLDS), "bev_loose": ("bev", LOOSE_IOU_THRESHOLDS)}
"""The AP tables a metric keeps: the name of each (results' keys are ``ap<name>_<difficulty>``), its overlap
and the class's threshold for it."""
NEIGHBOURS = {"Car": "Van", "Pedestrian": "Person_sitting"}  # counted neither way for the class
RECALL_POINTS = 40


@dataclass(frozen=True)
class Object3D:
    """One line of a KITTI label file (a detection when ``score`` is set)."""

    cls: str
    truncated: float
    occluded: int
    alpha: float
    bbox: tuple[float, float, float, float]       # left, top, right, bottom (px)
    dimensions: tuple[float, float, float]        # height, width, length (m)
    location: tuple[float, float, float]          # x, y, z of the bottom face's centre (m)
    rotation_y: float
    score: float | None = None

    @property
    def height_2d(self) -> float:
        return self.bbox[3] - self.bbox[1]


def bev_corners(box: Object3D) -> list[tuple[float, float]]:
    """The box's footprint in the x-z plane, four corners counter-clockwise seen from above."""
    _, w, length = box.dimensions
    x, _, z = box.location
    c, s = math.cos(box.rotation_y), math.sin(box.rotation_y)
    local = [(length / 2, w / 2), (-length / 2, w / 2), (-length / 2, -w / 2), (length / 2, -w / 2)]
    # rotation about y by rotation_y: x' = c x + s z, z' = -s x + c z
    return [(x + c * u + s * v, z - s * u + c * v) for u, v in local]


def box_corners(box: Object3D) -> list[tuple[float, float, float]]:
    """The box's eight corners in the camera frame: the footprint's four (:func:`bev_corners`) on the
    bottom face, then the same four on the top face (y up by the height: y points down)."""
    height = box.dimensions[0]
    y = box.location[1]
    footprint = bev_corners(box)
    return [(x, y, z) for x, z in footprint] + [(x, y - height, z) for x, z in footprint]


def polygon_area(points: Sequence[tuple[float, float]]) -> float:
    """The area of a simple polygon (shoelace), whichever way round."""
    n = len(points)
    return abs(sum(points[i][0] * points[(i + 1) % n][1] - points[(i + 1) % n][0] * points[i][1]
                   for i in range(n))) / 2


def _clip(subject: list[tuple[float, float]], a: tuple[float, float], b: tuple[float, float],
          inside_sign: float) -> list[tuple[float, float]]:
    """The part of ``subject`` on the inner side of the line a-b (Sutherland-Hodgman, one edge)."""
    def side(p):
        return inside_sign * ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]))

    out = []
    for i, p in enumerate(subject):
        q = subject[(i + 1) % len(subject)]
        sp, sq = side(p), side(q)
        if sp >= 0:
            out.append(p)
        if (sp >= 0) != (sq >= 0):
            t = sp / (sp - sq)
            out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return out


def convex_intersection(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> float:
    """The area shared by two convex polygons."""
    orientation = math.copysign(1.0, sum(b[i][0] * b[(i + 1) % len(b)][1] - b[(i + 1) % len(b)][0] * b[i][1]
                                         for i in range(len(b))))
    region = list(a)
    for i in range(len(b)):
        if not region:
            return 0.0
        region = _clip(region, b[i], b[(i + 1) % len(b)], orientation)
    return polygon_area(region) if len(region) >= 3 else 0.0


def iou_bev(a: Object3D, b: Object3D) -> float:
    """Intersection over union of the two footprints in the bird's-eye view."""
    pa, pb = bev_corners(a), bev_corners(b)
    inter = convex_intersection(pa, pb)
    union = polygon_area(pa) + polygon_area(pb) - inter
    return inter / union if union > 0 else 0.0


def iou_3d(a: Object3D, b: Object3D) -> float:
    """Intersection over union of the two boxes: the footprints' overlap times the heights' (y points
    down, so a box spans y - height .. y)."""
    inter_bev = convex_intersection(bev_corners(a), bev_corners(b))
    (ha, wa, la), (hb, wb, lb) = a.dimensions, b.dimensions
    overlap = max(0.0, min(a.location[1], b.location[1]) - max(a.location[1] - ha, b.location[1] - hb))
    inter = inter_bev * overlap
    union = ha * wa * la + hb * wb * lb - inter
    return inter / union if union > 0 else 0.0


OVERLAPS = {"3d": iou_3d, "bev": iou_bev}


def min_height(difficulty: str, height_scale: float = 1.0) -> float:
    """The least 2D height (px) of a box that counts at ``difficulty`` in images ``height_scale`` times
    KITTI's height."""
    return DIFFICULTIES[difficulty][0] * height_scale


def _counts(box: Object3D, cls: str, difficulty: str, height_scale: float = 1.0) -> int:
    """1: the box counts for ``cls`` at ``difficulty``; 0: ignored (a detection on it is neither
    right nor wrong); -1: another class."""
    _, max_occlusion, max_truncation = DIFFICULTIES[difficulty]
    if box.cls == cls:
        hard_enough = (box.height_2d >= min_height(difficulty, height_scale) and box.occluded <= max_occlusion
                       and box.truncated <= max_truncation)
        return 1 if hard_enough else 0
    return 0 if NEIGHBOURS.get(cls) == box.cls else -1


def _match_image(truth: Sequence[Object3D], detections: Sequence[Object3D], cls: str, difficulty: str,
                 overlap, threshold: float, height_scale: float = 1.0) -> tuple[list[tuple[float, bool]], int]:
    """(score, true positive) for each counted detection of one image, and the image's counted truths."""
    status = [_counts(t, cls, difficulty, height_scale) for t in truth]
    taken = [False] * len(truth)
    least = min_height(difficulty, height_scale)
    scored = []
    for det in sorted((d for d in detections if d.cls == cls), key=lambda d: -(d.score or 0.0)):
        overlaps = [(overlap(det, t), i) for i, t in enumerate(truth) if status[i] >= 0 and not taken[i]]
        overlaps = [(iou, i) for iou, i in overlaps if iou >= threshold]
        counted = [c for c in overlaps if status[c[1]] == 1]  # a counted box before an ignored one
        best = max(counted or overlaps, default=(0.0, None))[1]
        if best is not None:
            taken[best] = True
            if status[best] == 1:
                scored.append((det.score or 0.0, True))
            continue  # on an ignored box: not counted
        if det.height_2d >= least:  # KITTI does not count false positives smaller than the difficulty's
            scored.append((det.score or 0.0, False))
    return scored, sum(s == 1 for s in status)


def average_precision(truth: Sequence[Sequence[Object3D]], detections: Sequence[Sequence[Object3D]],
                      cls: str = "Car", difficulty: str = "moderate", kind: str = "3d",
                      threshold: float | None = None, height_scale: float | Sequence[float] = 1.0) -> float:
    """AP (0-1) of ``cls`` over images (``truth[k]`` and ``detections[k]`` are image k's boxes) at
    ``difficulty``, with the 3-D or bird's-eye-view (``kind``) overlap at ``threshold`` (default the
    class's), 40 recall points; for images ``height_scale`` times KITTI's height (one factor, or one per
    image; the difficulties' least heights scale with it). NaN when no box of the class counts at that difficulty."""
    if len(truth) != len(detections):
        raise ValueError(f"{len(truth)} images of ground truth but {len(detections)} of detections")
    if difficulty not in DIFFICULTIES or kind not in OVERLAPS:
        raise ValueError(f"difficulty must be one of {tuple(DIFFICULTIES)} and kind one of {tuple(OVERLAPS)}")
    threshold = IOU_THRESHOLDS.get(cls, 0.5) if threshold is None else threshold
    scales = [height_scale] * len(truth) if isinstance(height_scale, (int, float)) else list(height_scale)
    if len(scales) != len(truth):
        raise ValueError(f"{len(truth)} images but {len(scales)} height scales")
    scored, positives = [], 0
    for t, d, scale in zip(truth, detections, scales):
        s, n = _match_image(t, d, cls, difficulty, OVERLAPS[kind], threshold, scale)
        scored += s
        positives += n
    if positives == 0:
        return float("nan")
    scored.sort(key=lambda s: -s[0])
    precision, recall, tp = [], [], 0
    for k, (_, hit) in enumerate(scored, 1):
        tp += hit
        precision.append(tp / k)
        recall.append(tp / positives)
    for k in range(len(precision) - 2, -1, -1):  # the best precision at this recall or any higher
        precision[k] = max(precision[k], precision[k + 1])
    total = 0.0
    for point in range(1, RECALL_POINTS + 1):
        r = point / RECALL_POINTS
        reached = next((k for k, value in enumerate(recall) if value >= r - 1e-12), None)
        total += precision[reached] if reached is not None else 0.0
    return total / RECALL_POINTS


def kitti_ap_table(truth, detections, cls: str = "Car",
                   height_scale: float | Sequence[float] = 1.0) -> dict[str, dict[str, float]]:
    """AP3D and AP-BEV (in %) at easy, moderate and hard, at the class's overlap (the paper's table 8 for
    one class: ``3d``, ``bev``) and at the loose one (``3d_loose``, ``bev_loose``)."""
    return {name: {d: 100 * average_precision(truth, detections, cls, d, kind, thresholds.get(cls, min(thresholds.values())),
                                               height_scale)
                   for d in DIFFICULTIES}
            for name, (kind, thresholds) in AP_KINDS.items()}
