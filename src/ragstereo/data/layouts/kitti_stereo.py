"""KITTI 2012 and 2015 stereo training sets, combined into one scene split 90 / 10.

Layout under the data root (the official folder names)::

    <root>/kitti2012/training/colored_0/<id>_10.png    left       colored_1/   right
    <root>/kitti2012/training/disp_occ/<id>_10.png     uint16, d = p / 256
    <root>/kitti2015/training/image_2/<id>_10.png      left       image_3/     right
    <root>/kitti2015/training/disp_occ_0/<id>_10.png   uint16, d = p / 256

Either year may be absent, not both.
"""

from __future__ import annotations

from pathlib import Path

from ragstereo.data.records import LayoutError, SceneSplit, StereoRecord, require_dir, require_file, seeded_split

NAME = "kitti-stereo"
SCENES = ("kitti",)
YEARS = {"kitti2012": ("colored_0", "colored_1", "disp_occ"),
         "kitti2015": ("image_2", "image_3", "disp_occ_0")}


def scene_split(root: str | Path, scene: str = "kitti", seed: int = 0) -> SceneSplit:
    root = require_dir(Path(root), "KITTI 2012/2015 data root")
    if scene not in SCENES:
        raise ValueError(f"unknown KITTI stereo scene {scene!r}; known: {SCENES}")
    present = [y for y in YEARS if (root / y).is_dir()]
    if not present:
        raise LayoutError(f"KITTI 2012/2015: missing folder {root / 'kitti2012'} (and {root / 'kitti2015'})")
    records = []
    for year in present:
        left_name, right_name, disp_name = YEARS[year]
        base = require_dir(root / year / "training", f"KITTI {year}")
        left_dir, right_dir, disp_dir = (require_dir(base / n, f"KITTI {year}")
                                         for n in (left_name, right_name, disp_name))
        for disp in sorted(disp_dir.glob("*_10.png")):
            left = require_file(left_dir / disp.name, f"KITTI {year} left image")
            right = require_file(right_dir / disp.name, f"KITTI {year} right image")
            records.append(StereoRecord(left, right, disp, scene, "kitti", {"year": year}))
    if not records:
        raise LayoutError(f"KITTI 2012/2015: no '*_10.png' disparity maps under {root}")
    train, test = seeded_split(records, 0.9, seed, scene)
    return SceneSplit(scene, train, test)
