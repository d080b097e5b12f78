"""Dataset layouts: each module maps a data root to the train/test records of its scenes.

Every layout module has ``NAME``, ``SCENES`` and ``scene_split(root, scene, seed) -> SceneSplit``,
and raises :class:`~ragstereo.data.records.LayoutError` naming the first missing folder or file.
"""

from __future__ import annotations

from types import ModuleType

from ragstereo.data.layouts import (cityscapes, drivingstereo, kitti_object, kitti_raw, kitti_stereo, middlebury,
                                    sceneflow, vkitti2)

LAYOUTS: dict[str, ModuleType] = {m.NAME: m for m in (drivingstereo, kitti_raw, kitti_stereo, vkitti2,
                                                       sceneflow, cityscapes, middlebury, kitti_object)}


def get_layout(name: str) -> ModuleType:
    try:
        return LAYOUTS[name]
    except KeyError:
        raise ValueError(f"unknown dataset layout {name!r}; known: {sorted(LAYOUTS)}") from None
