"""Virtual KITTI 2: scenes 01, 02, 06, 18, 20, each with the four rotated-camera variants, 80 / 20.

Layout under the data root (the official archives unpacked together)::

    <root>/Scene01/<variant>/frames/rgb/Camera_0/rgb_<n>.jpg       left   (Camera_1: right)
    <root>/Scene01/<variant>/frames/depth/Camera_0/depth_<n>.png   uint16 depth in cm

Disparity comes from the depth of the left camera: d = f B / z with f = 725.0087 px and
B = 0.532725 m. Frames of one scene from all its variants are pooled before the split.
"""

from __future__ import annotations

from pathlib import Path

from ragstereo.data.records import LayoutError, SceneSplit, StereoRecord, require_dir, require_file, seeded_split

NAME = "vkitti2"
SCENES = ("scene01", "scene02", "scene06", "scene18", "scene20")
VARIANTS = ("15-deg-left", "15-deg-right", "30-deg-left", "30-deg-right")


def scene_split(root: str | Path, scene: str, seed: int = 0) -> SceneSplit:
    root = require_dir(Path(root), "Virtual KITTI 2 data root")
    if scene not in SCENES:
        raise ValueError(f"unknown Virtual KITTI 2 scene {scene!r}; known: {SCENES}")
    scene_dir = require_dir(root / f"Scene{scene[-2:]}", f"Virtual KITTI 2 {scene}")
    records = []
    for variant in VARIANTS:
        frames = require_dir(scene_dir / variant / "frames", f"Virtual KITTI 2 {scene} {variant}")
        left_dir = require_dir(frames / "rgb" / "Camera_0", f"Virtual KITTI 2 {scene} {variant}")
        right_dir = require_dir(frames / "rgb" / "Camera_1", f"Virtual KITTI 2 {scene} {variant}")
        depth_dir = require_dir(frames / "depth" / "Camera_0", f"Virtual KITTI 2 {scene} {variant}")
        for left in sorted(left_dir.glob("rgb_*.jpg")):
            frame = left.stem.split("_", 1)[1]
            right = require_file(right_dir / left.name, f"Virtual KITTI 2 {scene} right image")
            depth = require_file(depth_dir / f"depth_{frame}.png", f"Virtual KITTI 2 {scene} depth")
            records.append(StereoRecord(left, right, depth, scene, "vkitti2", {"variant": variant}))
    if not records:
        raise LayoutError(f"Virtual KITTI 2 {scene}: no rgb_*.jpg frames under {scene_dir}")
    train, test = seeded_split(records, 0.8, seed, scene)
    return SceneSplit(scene, train, test)
