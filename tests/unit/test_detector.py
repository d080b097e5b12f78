"""The detection head: the coarse disparity it reads, its maps, and that it learns a scene's boxes."""

import math

import numpy as np
import pytest
import torch

from ragstereo.nn.detector import PRIOR, DetectionHead, coarse_disparity
from ragstereo.nn.network import NetConfig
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
    # decayed: at a constant 1e-2 the last steps oscillate (the depths decoded after step 300 were 15/25 m on
    # one host and 19/32 m on another); decayed, they settle at 15.0/25.0 on both
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, 300)
    losses = []
    for _ in range(300):
        loss = detection_loss(head(features, disparity), batch, CLASSES)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0]
    with torch.no_grad():
        found = decode(head.eval()(features, disparity)[0], P2, STRIDE, CLASSES, top_k=5, threshold=0.3)
    assert sorted(round(f.location[2]) for f in found if f.cls == "Car")[:2] == pytest.approx([15, 25], abs=2)
    assert all(math.isfinite(f.score) for f in found)


DETECTOR = NetConfig(maxdisp=24, feature_width=2, matching_width=2, task="detection")


def test_a_detector_answers_its_maps_and_the_coarse_disparity_on_the_one_third_grid():
    from ragstereo.nn.network import StereoNet, layer_names

    net = StereoNet(DETECTOR).eval()
    assert layer_names(DETECTOR)[-1] == "detection_head" and "detection_head" not in layer_names(DETECTOR.matcher)
    left = torch.rand(2, 3, 25, 50)  # padded to the stride, cropped back to ceil(25 / 3) x ceil(50 / 3)
    with torch.no_grad():
        maps = net(left, left.roll(2, dims=3))
    assert maps.shape == (2, channels(DETECTOR.classes) + 1, 9, 17)
    disparity = maps[:, -1]
    assert (disparity >= 0).all() and (disparity <= DETECTOR.maxdisp).all()


def test_a_stereo_networks_weights_start_a_detector_whose_head_keeps_its_own():
    from ragstereo.nn.network import StereoNet, load_from

    torch.manual_seed(0)
    stereo, detector = StereoNet(DETECTOR.matcher), StereoNet(DETECTOR)
    head = {k: v.clone() for k, v in detector.units["detection_head"].state_dict().items()}
    load_from(detector, stereo)
    assert all(torch.equal(v, stereo.state_dict()[k]) for k, v in detector.state_dict().items()
               if not k.startswith("units.detection_head."))
    assert all(torch.equal(v, head[k]) for k, v in detector.units["detection_head"].state_dict().items())
    with pytest.raises(RuntimeError, match="not the same network"):  # one Feature Net cell fewer
        load_from(StereoNet(DETECTOR), StereoNet(NetConfig(maxdisp=24, feature_width=2, matching_width=2,
                                                           feature_path=(0, 1, 0))))


def test_every_scene_gets_a_detection_head_of_its_own_and_training_it_leaves_the_first_scene_bit_identical():
    from ragstereo.nn.genotype import BASE_GENOTYPE
    from ragstereo.nn.growing import GrowingNet
    from ragstereo.search.growth import GrowthConfig, scene_owned

    assert scene_owned("detection_head", GrowthConfig()) and not scene_owned("matching_head", GrowthConfig())
    assert scene_owned("matching_head", GrowthConfig(new_head=True)) and not scene_owned("feature_cell0", GrowthConfig())
    torch.manual_seed(0)
    net = GrowingNet(DETECTOR)
    net.begin_scene(BASE_GENOTYPE)
    net.commit_path([net.add_new_unit(n, u) for n, u in net.new_units(BASE_GENOTYPE).items()])
    left, right = torch.rand(1, 3, 24, 48), torch.rand(1, 3, 24, 48)
    net.eval()
    before = net.forward_scene(0, left, right).detach().clone()
    net.begin_scene(BASE_GENOTYPE)  # the second scene: every old unit reused, a head of its own
    head = net.layers.index("detection_head")
    path = [0] * len(net.layers)
    path[head] = net.add_new_unit("detection_head", net.new_units(BASE_GENOTYPE)["detection_head"])
    own = net.owned_units(path, 1)
    optimizer = torch.optim.Adam([p for unit in own for p in unit.parameters()], lr=0.05)
    for _ in range(3):
        net.train_only(own)
        loss = net.forward_path(path, left, right)[:, :-1].square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    net.commit_path(path)
    net.eval()
    assert net.paths[1][head] == 1 != net.paths[0][head]
    assert torch.equal(net.forward_scene(0, left, right), before)
    assert not torch.equal(net.forward_scene(1, left, right), before)
