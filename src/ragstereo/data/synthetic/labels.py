"""KITTI object labels for a rendered view: every labelled box of the world (cars, pedestrians, poles)
that the view sees, with its exact 3D box, its 2D box, truncation and occlusion.

A box's length is along the road (z) turned by its heading, so its label has ``rotation_y`` = heading
- pi/2 (KITTI's -pi/2: an object facing away from the camera, length along +z). Truncation is the
share of the projected 2D box outside the image; occlusion KITTI's levels from the share of the
box's pixels that the view sees (0: at least 80 %, 1: at least 40 %, 2: less). A box the view does
not see at all gets no label.
"""

from __future__ import annotations

import math

import numpy as np

from ragstereo.data.synthetic.render import Camera, View, World, _intersect_box, _ray_grid, _screen_window
from ragstereo.tasks.detection import Object3D

HEADING = -math.pi / 2  # the length along +z
VISIBLE_LEVELS = (0.8, 0.4)  # the least visible share of occlusion levels 0 and 1


def _corners(box, origin_x: float) -> np.ndarray:
    return box.corners() - np.array([origin_x, 0.0, 0.0])


def object_labels(world: World, view: View, cam: Camera, origin_x: float = 0.0) -> list[Object3D]:
    """The labels of the boxes ``view`` (rendered by a camera at (origin_x, 0, 0)) sees."""
    if view.surface is None:
        raise ValueError("the view carries no surface map (render it with render_view)")
    a, b = _ray_grid(cam)
    labels = []
    for k, box in enumerate(world.boxes):
        if not box.kind:
            continue
        corners = _corners(box, origin_x)
        win = _screen_window(box, cam, origin_x)
        if win is None or corners[:, 2].max() <= 0.1:
            continue
        t, _ = _intersect_box(origin_x, a[win], b[win], box)
        would, seen = int(np.isfinite(t).sum()), int((view.surface[win] == k + 1).sum())
        if seen == 0 or would == 0:
            continue
        front = corners[corners[:, 2] > 0.1]
        us, vs = cam.focal * front[:, 0] / front[:, 2] + cam.cx, cam.focal * front[:, 1] / front[:, 2] + cam.cy
        raw = (us.min(), vs.min(), us.max(), vs.max())
        clipped = (max(raw[0], 0.0), max(raw[1], 0.0), min(raw[2], cam.width - 1.0), min(raw[3], cam.height - 1.0))
        area = lambda r: max(r[2] - r[0], 0.0) * max(r[3] - r[1], 0.0)
        truncated = 1.0 - area(clipped) / area(raw) if area(raw) > 0 else 1.0
        if len(front) < len(corners):  # reaching behind the camera: its projection is cut off too
            truncated = max(truncated, 0.5)
        share = seen / would
        occluded = 0 if share >= VISIBLE_LEVELS[0] else 1 if share >= VISIBLE_LEVELS[1] else 2
        (x0, y0, z0), (x1, y1, z1) = box.lo, box.hi
        location = ((x0 + x1) / 2 - origin_x, y1, (z0 + z1) / 2)  # the bottom centre; turning keeps it
        rotation_y = math.remainder(HEADING + box.heading, 2 * math.pi)
        alpha = math.remainder(rotation_y - math.atan2(location[0], location[2]), 2 * math.pi)  # in [-pi, pi]
        labels.append(Object3D(box.kind, round(min(max(truncated, 0.0), 1.0), 4), occluded, alpha, clipped,
                               (y1 - y0, x1 - x0, z1 - z0), location, rotation_y))
    return labels
