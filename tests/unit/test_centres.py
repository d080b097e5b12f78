"""3D boxes as a centre-based head's maps and back: targets, loss and decoding."""

import math

import numpy as np
import pytest
import torch

from ragstereo.tasks.centres import (DetectionMeter, _box_2d, back_project, channels, decode, detection_loss, encode,
                                     project, training_loss)
from ragstereo.tasks.detection import Object3D, iou_3d

P2 = np.array([[200.0, 0.0, 120.0, 0.0], [0.0, 200.0, 40.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
SIZE, STRIDE, CLASSES = (96, 240), 3, ("Car", "Pedestrian")


def box(cls, x, z, heading=-math.pi / 2, dims=(1.5, 1.8, 4.2)):
    return Object3D(cls, 0.0, 0, 0.0, (100.0, 30.0, 140.0, 60.0), dims, (x, 1.65, z), heading)


def test_projection_and_back_projection_are_inverse():
    point = (1.2, -0.4, 17.0)
    u, v, depth = project(P2, point)
    assert back_project(P2, u, v, depth) == pytest.approx(point)


def _logits(targets):
    """Maps a perfect head would answer: the targets, the heat map as logits."""
    heat = targets["heat"].clamp(1e-6, 1 - 1e-6)
    return torch.cat([torch.log(heat / (1 - heat)), targets["regression"]])


def test_decoding_a_perfect_heads_maps_gives_the_boxes_back():
    objects = [box("Car", -2.0, 15.0, heading=0.3), box("Car", 3.0, 25.0), box("Pedestrian", 0.5, 9.0, heading=1.0,
                                                                                 dims=(1.7, 0.6, 0.8))]
    targets = encode(objects, P2, SIZE, STRIDE, CLASSES)
    assert targets["heat"].shape == (2, 32, 80) and int(targets["mask"].sum()) == 3
    found = decode(_logits(targets), P2, STRIDE, CLASSES)
    assert len(found) == 3
    for obj in objects:
        match = max(found, key=lambda f: iou_3d(f, obj) if f.cls == obj.cls else -1)
        assert iou_3d(match, obj) == pytest.approx(1.0, abs=1e-4) and match.score > 0.99  # float32 maps
        assert match.rotation_y == pytest.approx(obj.rotation_y) and match.dimensions == pytest.approx(obj.dimensions)
        left, top, right, bottom = match.bbox  # the rectangle around the projected corners
        u, v, _ = project(P2, obj.location)  # the bottom face's centre
        assert left < u < right and top < v <= bottom + 1e-6 and match.bbox == pytest.approx(_box_2d(obj, P2), abs=0.01)


def test_objects_out_of_view_behind_the_camera_or_of_other_classes_are_not_drawn():
    objects = [box("Car", 0.0, -10.0), box("Car", 60.0, 10.0), box("Pole", 0.0, 12.0), box("Car", 0.0, 0.2)]
    targets = encode(objects, P2, SIZE, STRIDE, CLASSES)
    assert not targets["mask"].any() and targets["heat"].max() == 0


def test_the_loss_is_least_for_the_targets_and_falls_towards_them():
    targets = encode([box("Car", -2.0, 15.0), box("Car", 3.0, 25.0)], P2, SIZE, STRIDE, CLASSES)
    batch = {k: v[None] for k, v in targets.items()}
    perfect = _logits(targets)[None]
    off = perfect.clone()
    off[:, 2:] += 0.5  # every regression half off
    blank = torch.zeros_like(perfect)
    losses = [float(detection_loss(m, batch, CLASSES)) for m in (perfect, off, blank)]
    assert losses[0] < losses[2] and losses[0] < losses[1]  # (the focal loss of a Gaussian is not 0 at it)
    assert losses[1] - losses[0] == pytest.approx(0.5 * 8, rel=1e-3)  # L1 of 8 channels, mean over 2 objects
    maps = blank.clone().requires_grad_()
    detection_loss(maps, batch, CLASSES).backward()
    assert maps.grad[0, 0][targets["mask"]].lt(0).all()  # the centre logits are pushed up at the peaks
    with pytest.raises(ValueError, match="channels"):
        detection_loss(torch.zeros(1, 5, 32, 80), batch, CLASSES)
    assert channels(CLASSES) == 10


def test_the_meter_scores_a_perfect_heads_maps_100_and_no_boxes_0():
    objects = [box("Car", -2.0, 15.0, heading=0.3), box("Car", 3.0, 25.0)]
    objects = [Object3D(**{**o.__dict__, "bbox": _box_2d(o, P2)}) for o in objects]  # the boxes as drawn
    maps = _logits(encode(objects, P2, SIZE, STRIDE, CLASSES))[None]
    perfect, empty = DetectionMeter(CLASSES), DetectionMeter(CLASSES)
    perfect.update(maps, [objects], P2[None])
    empty.update(torch.cat([torch.full_like(maps[:, :2], -20.0), maps[:, 2:]], 1), [objects], P2[None])
    result = perfect.result()
    assert result["ap3d_moderate"] == pytest.approx(100.0) and result["ap3d_loose_moderate"] == pytest.approx(100.0)
    assert result["epe"] == pytest.approx(0.0)
    assert result["d1"] == pytest.approx(0.0) and result["images"] == 1 and result["boxes"] == 2
    assert empty.result()["ap3d_easy"] == 0.0 and empty.result()["epe"] == 100.0
    with pytest.raises(ValueError, match="images of maps"):
        perfect.update(maps, [objects, objects], P2[None])


def test_the_training_loss_adds_the_auxiliary_disparity_where_the_batch_has_it():
    objects = [box("Car", -2.0, 15.0)]
    maps = _logits(encode(objects, P2, SIZE, STRIDE, CLASSES))[None]
    disparity = torch.full((1, 1, SIZE[0] // STRIDE, SIZE[1] // STRIDE), 10.0)
    batch = {"left": torch.zeros(1, 3, *SIZE), "objects": [objects], "projection": torch.from_numpy(P2)[None]}
    pred = torch.cat([maps, disparity], 1)
    boxes_only = training_loss(pred, batch, CLASSES, maxdisp=48)
    truth = torch.full((1, *SIZE), 12.0)
    with_truth = training_loss(pred, {**batch, "disparity": truth, "valid": torch.ones(1, *SIZE, dtype=torch.bool)},
                               CLASSES, maxdisp=48)
    assert with_truth.item() == pytest.approx(boxes_only.item() + 0.5 * 1.5)  # smooth L1 of a 2 px miss: 1.5
