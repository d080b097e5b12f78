"""A procedural KITTI object set: rendered pairs and the labels of what their left views see, in KITTI's
object layout, so that the KITTI object loader (:mod:`ragstereo.data.layouts.kitti_object`) reads it as
it reads the real set::

    <out>/training/image_2/NNNNNN.png   left      image_3/   right
    <out>/training/label_2/NNNNNN.txt   the labels (class, truncation, occlusion, 2D box, 3D box, heading)
    <out>/training/calib/NNNNNN.txt     P0-P3 (P3: the right camera, tx = -focal x baseline), R0_rect, ...
    <out>/training/disp_2/NNNNNN.png    the left view's disparity (KITTI PNG): the detector's auxiliary target
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ragstereo.core.files import write_text
from ragstereo.data import formats
from ragstereo.data.layouts.kitti_object import DISPARITY_DIR, write_labels
from ragstereo.data.synthetic import RenderSize, SceneSpec, render_stereo_pair
from ragstereo.data.synthetic.render import Camera


def calib_text(cam: Camera) -> str:
    """A KITTI object calibration file for the rig: every camera the left one but P3, the right one."""
    def row(name: str, values) -> str:
        return f"{name}: " + " ".join(f"{v:.12e}" for v in np.asarray(values, dtype=np.float64).ravel()) + "\n"

    left = np.array([[cam.focal, 0, cam.cx, 0], [0, cam.focal, cam.cy, 0], [0, 0, 1, 0]])
    right = left.copy()
    right[0, 3] = -cam.focal * cam.baseline
    rigid = np.hstack([np.eye(3), np.zeros((3, 1))])
    return (row("P0", left) + row("P1", left) + row("P2", left) + row("P3", right) + row("R0_rect", np.eye(3))
            + row("Tr_velo_to_cam", rigid) + row("Tr_imu_to_velo", rigid))


def write_object_set(out: str | os.PathLike, spec: SceneSpec, size: RenderSize, seed: int = 0,
                     frames: int | None = None, turn_vehicles: bool = True, progress: bool = False,
                     zoom: float = 1.0) -> Path:
    """Render ``frames`` pairs of ``spec`` (default the size's train + test pairs) with their labels into
    ``out`` (absent or empty; written whole or not at all); returns ``out``. The cars take headings of
    their own (``turn_vehicles``): along the road either way, and some across it. ``zoom`` multiplies the
    camera's focal length (:meth:`RenderSize.camera`); the calibration files say the one used."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} is not empty; choose an empty folder for the object set")
    cam = size.camera(zoom)
    with formats.staged_directory(out) as tmp:
        base = tmp / "training"
        count = size.train + size.test if frames is None else frames
        for index in tqdm(range(count), desc=f"render {out.name}", unit="pair", disable=not progress, leave=False):
            pair = render_stereo_pair(spec, cam, seed, index, labels=True, turn_vehicles=turn_vehicles)
            name = f"{index:06d}"
            formats.write_image(base / "image_2" / f"{name}.png", pair["left"])
            formats.write_image(base / "image_3" / f"{name}.png", pair["right"])
            formats.write_kitti_disparity(base / DISPARITY_DIR / f"{name}.png", pair["disparity"], pair["valid"])
            write_labels(base / "label_2" / f"{name}.txt", pair.get("objects", []))
            write_text(base / "calib" / f"{name}.txt", calib_text(cam))
    return out
