"""DrivingStereo, the four weather subsets at half size (881 x 400).

Layout under the data root (the embedded synthetic benchmark is written the same way)::

    <root>/<weather>/left-image-half-size/<name>.{jpg,png}
    <root>/<weather>/right-image-half-size/<name>.{jpg,png}
    <root>/<weather>/disparity-map-half-size/<name>.png      uint16, d = p / 256
    <root>/<weather>/depth-map-half-size/<name>.png          optional, uint16, z = p / 256 metres
    <root>/splits/<weather>_{train,test}.txt                  optional split lists

Split lists hold one left-image path per line, relative to the root. A scene with split lists
may have any name (the synthetic road and proxy benchmarks use this). Without them the split is
drawn deterministically: 400 train / 100 test pairs per weather as in the paper (proportionally
fewer on a smaller copy).
"""

from __future__ import annotations

from pathlib import Path

from ragstereo.data.records import (LayoutError, SceneSplit, StereoRecord, list_images, read_split_list,
                                    require_dir, require_file, seeded_split)

NAME = "drivingstereo"
SCENES = ("cloudy", "foggy", "rainy", "sunny")
LEFT, RIGHT, DISP = "left-image-half-size", "right-image-half-size", "disparity-map-half-size"
DEPTH = "depth-map-half-size"
COUNTS = (400, 100)


def _record(root: Path, rel: str, scene: str) -> StereoRecord:
    left = root / rel
    if LEFT not in left.parts:
        raise LayoutError(f"DrivingStereo split entry {rel!r} is not under a {LEFT} folder")
    parts = list(left.parts)
    i = len(parts) - 1 - parts[::-1].index(LEFT)
    right = Path(*parts[:i], RIGHT, *parts[i + 1:])
    disp = Path(*parts[:i], DISP, *parts[i + 1:]).with_suffix(".png")
    for path, what in ((left, "left image"), (right, "right image"), (disp, "disparity map")):
        require_file(path, f"DrivingStereo {scene} {what}")
    depth = Path(*parts[:i], DEPTH, *parts[i + 1:]).with_suffix(".png")
    return StereoRecord(left, right, disp, scene, "kitti", depth=depth if depth.is_file() else None)


def scene_split(root: str | Path, scene: str, seed: int = 0) -> SceneSplit:
    root = require_dir(Path(root), "DrivingStereo data root")
    lists = [root / "splits" / f"{scene}_{part}.txt" for part in ("train", "test")]
    if scene not in SCENES and not all(p.is_file() for p in lists):  # other scenes need their split lists
        raise ValueError(f"unknown DrivingStereo scene {scene!r}; known: {SCENES} (or any scene with "
                         f"split lists under {root / 'splits'}, as the synthetic benchmarks write)")
    scene_dir = require_dir(root / scene, f"DrivingStereo weather {scene}")
    for sub in (LEFT, RIGHT, DISP):
        require_dir(scene_dir / sub, f"DrivingStereo {scene}")
    if all(p.is_file() for p in lists):
        train_rel, test_rel = (read_split_list(p) for p in lists)
    else:
        names = [str(p.relative_to(root)) for p in list_images(scene_dir / LEFT)]
        if not names:
            raise LayoutError(f"DrivingStereo {scene}: no images in {scene_dir / LEFT}")
        train_rel, test_rel = seeded_split(names, COUNTS, seed, scene)
    return SceneSplit(scene, [_record(root, r, scene) for r in train_rel],
                      [_record(root, r, scene) for r in test_rel])
