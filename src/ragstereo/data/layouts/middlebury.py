"""Middlebury 2014 stereo scenes, one pair each, in the benchmark's own layout::

    <root>/<scene>/im0.png   left      im1.png   right
    <root>/<scene>/disp0.pfm           left disparity, +inf where unknown
    <root>/<scene>/calib.txt           cam0, cam1, doffs, baseline (mm)

A scene is one test pair (nothing to train on); records carry ``meta["resize"]`` when the
benchmark evaluates at another size than the files'.
"""

from __future__ import annotations

from pathlib import Path

from ragstereo.data.records import SceneSplit, StereoRecord, require_dir, require_file

NAME = "middlebury"
SCENES = ("motorcycle",)


def scene_split(root: str | Path, scene: str, seed: int = 0, resize: tuple[int, int] | None = None) -> SceneSplit:
    folder = require_dir(Path(root) / scene, f"Middlebury scene {scene}")
    files = [require_file(folder / n, f"Middlebury {scene}") for n in ("im0.png", "im1.png", "disp0.pfm")]
    meta = {"calib": str(folder / "calib.txt")}
    if resize is not None:
        meta["resize"] = list(resize)
    record = StereoRecord(files[0], files[1], files[2], scene, disparity_format="pfm", meta=meta)
    return SceneSplit(scene, [], [record])
