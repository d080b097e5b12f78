"""KITTI's 3D object training set, as the paper's three continual scenes KITTI_1 -> KITTI_2 -> KITTI_3.

Layout under the data root (the official folder names)::

    <root>/training/image_2/<id>.png    left        image_3/<id>.png   right
    <root>/training/label_2/<id>.txt    one object per line (KITTI's 15 fields)
    <root>/training/calib/<id>.txt      P0-P3, R0_rect, Tr_velo_to_cam, ...
    <root>/training/disp_2/<id>.png     optional: the left view's disparity (KITTI PNG), the detector's
                                        auxiliary target (the procedural object sets write it; KITTI has none)

The frames are split into three folds by a seeded permutation (the same seed, the same folds), each
fold a scene split 90 / 10 into train and test; scene ``all`` is every frame, split the same way (a
root per scene, as the procedural weather object sets are written). Labels are read and written by
:func:`read_labels` and :func:`write_labels` (detections carry a 16th field, the score).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ragstereo.core.files import write_text
from ragstereo.data.formats import FormatError
from ragstereo.data.records import LayoutError, SceneSplit, StereoRecord, require_dir, require_file, seeded_split
from ragstereo.tasks.detection import Object3D

NAME = "kitti-object"
SCENES = ("kitti-1", "kitti-2", "kitti-3")  # the folds; scene WHOLE reads every frame as one scene
WHOLE = "all"
DISPARITY_DIR = "disp_2"
FIELDS = 15  # type truncated occluded alpha left top right bottom height width length x y z rotation_y [score]


def read_labels(path: str | Path) -> list[Object3D]:
    """The objects of one KITTI label file; a line that is not 15 or 16 numbers after the class, or a
    non-finite value, is a :class:`FormatError` naming the file and line."""
    path = Path(path)
    objects = []
    for number, line in enumerate(require_file(path, "KITTI label file").read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) not in (FIELDS, FIELDS + 1):
            raise FormatError(path, f"line {number} has {len(parts)} fields, {FIELDS} (or {FIELDS + 1} with a "
                                    "score) expected")
        try:
            values = [float(v) for v in parts[1:]]
        except ValueError:
            raise FormatError(path, f"line {number}: not a number among {parts[1:]}") from None
        if not all(math.isfinite(v) for v in values):
            raise FormatError(path, f"line {number}: a value is not finite")
        objects.append(Object3D(parts[0], values[0], int(values[1]), values[2], tuple(values[3:7]),
                                tuple(values[7:10]), tuple(values[10:13]), values[13],
                                values[14] if len(values) == FIELDS else None))
    return objects


def label_line(obj: Object3D) -> str:
    """One object as a KITTI label line (with its score when it is a detection)."""
    numbers = [obj.truncated, obj.occluded, obj.alpha, *obj.bbox, *obj.dimensions, *obj.location, obj.rotation_y]
    text = " ".join([obj.cls, f"{numbers[0]:.2f}", str(int(numbers[1]))] + [f"{v:.2f}" for v in numbers[2:]])
    return text + (f" {obj.score:.4f}" if obj.score is not None else "")


def write_labels(path: str | Path, objects: list[Object3D]) -> None:
    """``objects`` as a KITTI label file (written whole or not at all)."""
    write_text(path, "".join(label_line(o) + "\n" for o in objects))


def read_projection(path: str | Path, name: str = "P2") -> np.ndarray:
    """The 3 x 4 projection matrix ``name`` of a KITTI object calibration file."""
    path = Path(path)
    for line in require_file(path, "KITTI calibration file").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key.strip() == name:
            values = rest.split()
            if len(values) != 12:
                raise FormatError(path, f"{name} has {len(values)} numbers, 12 expected")
            return np.array([float(v) for v in values], dtype=np.float64).reshape(3, 4)
    raise FormatError(path, f"no {name} line")


def scene_split(root: str | Path, scene: str = "kitti-1", seed: int = 0) -> SceneSplit:
    root = require_dir(Path(root), "KITTI object data root")
    if scene not in SCENES and scene != WHOLE:
        raise ValueError(f"unknown KITTI object scene {scene!r}; known: {SCENES} and {WHOLE!r} (every frame)")
    base = require_dir(root / "training", "KITTI object training set")
    left_dir, right_dir, label_dir, calib_dir = (require_dir(base / n, "KITTI object")
                                                 for n in ("image_2", "image_3", "label_2", "calib"))
    ids = sorted(p.stem for p in label_dir.glob("*.txt"))
    if len(ids) < len(SCENES):
        raise LayoutError(f"KITTI object: {len(ids)} label files under {label_dir}, at least {len(SCENES)} needed")
    order = np.random.default_rng([seed, 3]).permutation(len(ids))
    fold = sorted(ids) if scene == WHOLE else [ids[i] for i in order[SCENES.index(scene)::len(SCENES)]]
    disparity = base / DISPARITY_DIR
    records = [StereoRecord(require_file(left_dir / f"{i}.png", "KITTI object left image"),
                            require_file(right_dir / f"{i}.png", "KITTI object right image"),
                            (disparity / f"{i}.png") if (disparity / f"{i}.png").is_file() else None, scene, "kitti",
                            {"labels": str(require_file(label_dir / f"{i}.txt", "KITTI label file")),
                             "calib": str(require_file(calib_dir / f"{i}.txt", "KITTI calibration file"))})
               for i in fold]
    train, test = seeded_split(records, 0.9, seed, scene)
    return SceneSplit(scene, train, test)
