"""KITTI raw, grouped into the paper's four environments, with projected disparity ground truth.

Layout under the data root::

    <root>/<scene>/<drive>/image_02/data/<frame>.png       left colour camera
    <root>/<scene>/<drive>/image_03/data/<frame>.png       right colour camera
    <root>/<scene>/<drive>/proj_disp/<frame>.png            uint16, d = p / 256 (LiDAR projected)
    <root>/splits/<scene>.txt                               optional: lines "train <drive>" / "test <drive>"

with ``<scene>`` one of residential, city, road, campus. The paper takes two drives per scene,
one long drive for training and one for testing. Without a split file the drives of a scene are
sorted by name: the last is the test drive and all the others train, so no frame of a test
drive is ever seen in training (consecutive frames of one drive are near duplicates).
"""

from __future__ import annotations

from pathlib import Path

from ragstereo.data.records import (LayoutError, SceneSplit, StereoRecord, read_split_list,
                                    require_dir, require_file)

NAME = "kitti-raw"
SCENES = ("residential", "city", "road", "campus")


def _drive_records(drive_dir: Path, scene: str) -> list[StereoRecord]:
    left_dir = require_dir(drive_dir / "image_02" / "data", f"KITTI raw {scene}")
    right_dir = require_dir(drive_dir / "image_03" / "data", f"KITTI raw {scene}")
    disp_dir = require_dir(drive_dir / "proj_disp", f"KITTI raw {scene}")
    records = []
    for disp in sorted(disp_dir.glob("*.png")):  # frames with ground truth only
        left = require_file(left_dir / disp.name, f"KITTI raw {scene} left image")
        right = require_file(right_dir / disp.name, f"KITTI raw {scene} right image")
        records.append(StereoRecord(left, right, disp, scene, "kitti"))
    if not records:
        raise LayoutError(f"KITTI raw {scene}: no ground-truth frames in {disp_dir}")
    return records


def scene_split(root: str | Path, scene: str, seed: int = 0) -> SceneSplit:
    root = require_dir(Path(root), "KITTI raw data root")
    if scene not in SCENES:
        raise ValueError(f"unknown KITTI raw scene {scene!r}; known: {SCENES}")
    scene_dir = require_dir(root / scene, f"KITTI raw scene {scene}")
    split_file = root / "splits" / f"{scene}.txt"
    if split_file.is_file():
        entries = [line.split() for line in read_split_list(split_file)]
        bad = [e for e in entries if len(e) != 2 or e[0] not in ("train", "test")]
        if bad:
            raise LayoutError(f"{split_file}: lines must read 'train <drive>' or 'test <drive>', got {bad[0]}")
        train_drives = [d for part, d in entries if part == "train"]
        test_drives = [d for part, d in entries if part == "test"]
    else:
        drives = sorted(p.name for p in scene_dir.iterdir() if p.is_dir())
        if len(drives) < 2:
            raise LayoutError(f"KITTI raw {scene}: need at least two drives in {scene_dir}, found {len(drives)}")
        train_drives, test_drives = drives[:-1], drives[-1:]
    train = [r for d in train_drives for r in _drive_records(require_dir(scene_dir / d, "KITTI raw drive"), scene)]
    test = [r for d in test_drives for r in _drive_records(require_dir(scene_dir / d, "KITTI raw drive"), scene)]
    return SceneSplit(scene, train, test)
