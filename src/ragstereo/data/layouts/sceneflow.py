"""SceneFlow: the FlyingThings3D, Monkaa and Driving subsets, disparity as PFM.

Layout under the data root (the official archives, clean pass; ``frames_finalpass`` is used
when the clean pass is absent)::

    <root>/<subset>/frames_cleanpass/<...>/left/<n>.png     (right/ beside it)
    <root>/<subset>/disparity/<...>/left/<n>.pfm

with ``<subset>`` one of flyingthings3d, monkaa, driving. FlyingThings3D's own TRAIN / TEST
folders give its split; the other subsets are split 90 / 10 deterministically.
"""

from __future__ import annotations

from pathlib import Path

from ragstereo.data.records import LayoutError, SceneSplit, StereoRecord, require_dir, require_file, seeded_split

NAME = "sceneflow"
SCENES = ("flyingthings3d", "monkaa", "driving")
PASSES = ("frames_cleanpass", "frames_finalpass")


def scene_split(root: str | Path, scene: str, seed: int = 0) -> SceneSplit:
    root = require_dir(Path(root), "SceneFlow data root")
    if scene not in SCENES:
        raise ValueError(f"unknown SceneFlow subset {scene!r}; known: {SCENES}")
    subset = require_dir(root / scene, f"SceneFlow {scene}")
    frames = next((subset / p for p in PASSES if (subset / p).is_dir()), None)
    if frames is None:
        raise LayoutError(f"SceneFlow {scene}: missing folder {subset / PASSES[0]}")
    disp_root = require_dir(subset / "disparity", f"SceneFlow {scene}")
    records = []
    for left in sorted(frames.rglob("left/*.png")):
        rel = left.relative_to(frames)
        right = require_file(frames / Path(*rel.parts[:-2], "right", rel.name), f"SceneFlow {scene} right image")
        disp = require_file((disp_root / rel).with_suffix(".pfm"), f"SceneFlow {scene} disparity")
        records.append(StereoRecord(left, right, disp, scene, "pfm"))
    if not records:
        raise LayoutError(f"SceneFlow {scene}: no left/*.png frames under {frames}")
    if scene == "flyingthings3d" and any("TEST" in r.left.parts for r in records):
        test = [r for r in records if "TEST" in r.left.parts]
        train = [r for r in records if "TEST" not in r.left.parts]
        return SceneSplit(scene, train, test)
    train, test = seeded_split(records, 0.9, seed, scene)
    return SceneSplit(scene, train, test)
