"""The detection head: the coarse disparity it reads, its maps, and that it learns a scene's boxes."""

import math

import numpy as np
import pytest
import torch

from ragstereo.nn.detector import PRIOR, DetectionHead, coarse_disparity
from ragstereo.tasks.centres import channels, decode, detection_loss, encode
from ragstereo.tasks.detection import Object3D

P2 = np.array([[200.0, 0.0, 120.0, 0.0], [0.0, 200.0, 40.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
SIZE, STRIDE, CLASSES = (96, 240), 3, ("Car", "Pedestrian")


def test_the_coarse_disparity_of_a_sharp_peak_is_its_level_times_three():
    score = torch.full((2, 1, 8, 4, 5), -50.0)
    score[0, 0, 5] = 50.0
    score[1, 0, 2, :, :3] = 50.0
    score[1, 0, 6, :, 3:] = 50.0
    disparity = coarse_disparity(score)
    assert disparity.shape == (2, 4, 5)
    assert torch.allclose(disparity[0], torch.full((4, 5), 15.0))
    assert torch.allclose(disparity[1, :, :3], torch.full((4, 3), 6.0)) and torch.allclose(disparity[1, :, 3:],
                                                                                           torch.full((4, 2), 18.0))


def test_the_head_answers_the_maps_of_its_classes_and_starts_at_the_prior():
    head = DetectionHead(12, len(CLASSES), maxdisp=36).eval()
    maps = head(torch.rand(2, 12, 32, 80), torch.rand(2, 32, 80) * 36)
    assert maps.shape == (2, channels(CLASSES), 32, 80)
    assert torch.sigmoid(maps[:, :2]).mean().item() == pytest.approx(PRIOR, abs=0.05)
    with pytest.raises(ValueError):
        head(torch.rand(2, 12, 32, 80), torch.rand(2, 32, 81))
    with pytest.raises(ValueError):
        DetectionHead(12, 0, maxdisp=36)


def test_the_head_learns_a_scenes_boxes_from_features_and_disparity():
    # two cars whose positions and depths the inputs encode (features: a blob at each centre; the disparity
    # map: 300 / depth px over each car, as a stereo match with f * B = 300 would answer)
    objects = [Object3D("Car", 0.0, 0, 0.0, (60.0, 30.0, 110.0, 60.0), (1.5, 1.8, 4.2), (-2.0, 1.65, 15.0), 0.4),
               Object3D("Car", 0.0, 0, 0.0, (150.0, 32.0, 180.0, 52.0), (1.5, 1.7, 4.0), (3.0, 1.65, 25.0), -1.2)]
    targets = encode(objects, P2, SIZE, STRIDE, CLASSES)
    batch = {k: v[None] for k, v in targets.items()}
    torch.manual_seed(0)
    features = torch.rand(1, 12, 32, 80) * 0.1
    features[0, :2] += targets["heat"]
    disparity = torch.zeros(1, 32, 80)
    for obj in objects:
        one = encode([obj], P2, SIZE, STRIDE, CLASSES)["heat"].amax(0)
        disparity[0][one > 0.1] = 300.0 / obj.location[2]
    head = DetectionHead(12, len(CLASSES), maxdisp=36)
    optimizer = torch.optim.Adam(head.parameters(), lr=1e-2)
    losses = []
    for _ in range(300):
        loss = detection_loss(head(features, disparity), batch, CLASSES)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0]
    with torch.no_grad():
        found = decode(head.eval()(features, disparity)[0], P2, STRIDE, CLASSES, top_k=5, threshold=0.3)
    assert sorted(round(f.location[2]) for f in found if f.cls == "Car")[:2] == pytest.approx([15, 25], abs=2)
    assert all(math.isfinite(f.score) for f in found)
