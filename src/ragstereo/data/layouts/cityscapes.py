"""CityScapes stereo: four cities of the training set, 80 / 20, resized to a KITTI-like size.

Layout under the data root (the official archives)::

    <root>/leftImg8bit/train/<city>/<city>_<seq>_<frame>_leftImg8bit.png
    <root>/rightImg8bit/train/<city>/<city>_<seq>_<frame>_rightImg8bit.png
    <root>/disparity/train/<city>/<city>_<seq>_<frame>_disparity.png    d = (p - 1) / 256, p = 0 invalid

The records ask the dataset to resize to :data:`KITTI_SIZE` (``meta["resize"]``); disparity is
resized with a validity-weighted average and scaled by the width ratio, so invalid pixels stay
invalid and never blend zeros into their neighbours.
"""

from __future__ import annotations

from pathlib import Path

from ragstereo.data.records import LayoutError, SceneSplit, StereoRecord, require_dir, require_file, seeded_split

NAME = "cityscapes"
SCENES = ("bremen", "dusseldorf", "hamburg", "strasbourg")
KITTI_SIZE = (384, 1248)  # (height, width)


def scene_split(root: str | Path, scene: str, seed: int = 0) -> SceneSplit:
    root = require_dir(Path(root), "CityScapes data root")
    if scene not in SCENES:
        raise ValueError(f"unknown CityScapes city {scene!r}; known: {SCENES}")
    dirs = {kind: require_dir(root / kind / "train" / scene, f"CityScapes {scene}")
            for kind in ("leftImg8bit", "rightImg8bit", "disparity")}
    records = []
    for left in sorted(dirs["leftImg8bit"].glob("*_leftImg8bit.png")):
        stem = left.name[: -len("_leftImg8bit.png")]
        right = require_file(dirs["rightImg8bit"] / f"{stem}_rightImg8bit.png", f"CityScapes {scene} right image")
        disp = require_file(dirs["disparity"] / f"{stem}_disparity.png", f"CityScapes {scene} disparity")
        records.append(StereoRecord(left, right, disp, scene, "cityscapes", {"resize": KITTI_SIZE}))
    if not records:
        raise LayoutError(f"CityScapes {scene}: no *_leftImg8bit.png in {dirs['leftImg8bit']}")
    train, test = seeded_split(records, 0.8, seed, scene)
    return SceneSplit(scene, train, test)
