"""Pictures of 3D boxes a person can check: the boxes drawn into the left image, and a bird's-eye view.

Both are plain RGB arrays (uint8, H x W x 3), written with :func:`ragstereo.data.formats.write_image`.
Each class has its colour (:data:`COLOURS`); a box's front face (the side its heading points to) is drawn
in white so that the heading reads off the picture.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from PIL import Image, ImageDraw

from ragstereo.tasks.centres import project
from ragstereo.tasks.detection import Object3D, bev_corners, box_corners

COLOURS = {"Car": (255, 64, 64), "Pedestrian": (64, 200, 255), "Cyclist": (255, 200, 0), "Pole": (180, 180, 180)}
OTHER = (0, 255, 128)
FRONT = (255, 255, 255)
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
FRONT_EDGES = ((0, 3), (4, 7), (0, 4), (3, 7))  # corners 0 and 3 (and 4, 7 above) face +length: the heading
NEAREST = 0.3  # m: corners nearer the camera plane than this are not drawn (they would project far off)


def draw_boxes(image: np.ndarray, boxes: Sequence[Object3D], projection: np.ndarray) -> np.ndarray:
    """``image`` (H, W, 3; uint8 or float in [0, 1]) with every box's twelve edges drawn, through the 3 x 4
    ``projection`` (KITTI's P2); boxes with a corner behind the camera are left out."""
    picture = Image.fromarray(_as_uint8(image))
    pen = ImageDraw.Draw(picture)
    for box in boxes:
        corners = box_corners(box)
        if min(z for _, _, z in corners) < NEAREST:
            continue
        points = [project(projection, c)[:2] for c in corners]
        for a, b in EDGES:
            front = (a, b) in FRONT_EDGES
            pen.line([points[a], points[b]], fill=FRONT if front else COLOURS.get(box.cls, OTHER), width=1)
    return np.asarray(picture)


def draw_bev(boxes: Sequence[Object3D], reach: float = 60.0, side: float = 30.0, px_per_m: float = 8.0) -> np.ndarray:
    """A bird's-eye view of the boxes: x from -``side`` to ``side`` m left to right, z from 0 (the camera, at the
    bottom) to ``reach`` m upwards, ``px_per_m`` pixels a metre, grid lines every 10 m, each box's front white."""
    width, height = int(2 * side * px_per_m), int(reach * px_per_m)
    picture = Image.new("RGB", (width, height), (24, 24, 24))
    pen = ImageDraw.Draw(picture)

    def at(x: float, z: float) -> tuple[float, float]:
        return (x + side) * px_per_m, height - z * px_per_m

    for metres in range(10, int(reach) + 1, 10):
        pen.line([at(-side, metres), at(side, metres)], fill=(60, 60, 60))
    for metres in range(-int(side) // 10 * 10, int(side) + 1, 10):
        pen.line([at(metres, 0), at(metres, reach)], fill=(60, 60, 60))
    pen.polygon([at(0, 0), at(-0.8, 1.6), at(0.8, 1.6)], fill=(255, 255, 255))  # the camera
    for box in boxes:
        corners = [at(x, z) for x, z in bev_corners(box)]
        pen.polygon(corners, outline=COLOURS.get(box.cls, OTHER))
        pen.line([corners[0], corners[3]], fill=FRONT, width=2)  # the front
    return np.asarray(picture)


def _as_uint8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype == np.uint8:
        return image
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
