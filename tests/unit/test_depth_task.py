"""The monocular depth task's pieces: the network from the same cells, the SILog loss, the meter,
the depth maps the synthetic renderer writes beside the disparity."""

import math

import numpy as np
import pytest
import torch

from ragstereo.data import formats
from ragstereo.tasks.losses import silog_loss
from ragstereo.tasks.metrics import DepthMeter, depth_metrics
from ragstereo.tasks.task import DEPTH as DEPTH_TASK
from ragstereo.nn.network import NetConfig, StereoNet, count_parameters

DEPTH = NetConfig(maxdisp=24, feature_width=2, matching_width=2, task="depth", max_depth=50.0)


def test_depth_network_reads_the_left_view_only_and_answers_within_its_range():
    torch.manual_seed(0)
    net = StereoNet(DEPTH).eval()
    left = torch.rand(2, 3, 30, 50)  # not a multiple of the stride: padded, then cropped
    with torch.no_grad():
        depth = net(left, torch.rand_like(left))
        again = net(left, torch.zeros_like(left))
    assert depth.shape == (2, 30, 50) and torch.equal(depth, again)
    assert float(depth.min()) > 0 and float(depth.max()) < DEPTH.max_depth
    # the same cells and genotypes: the Matching Net's units are 2D versions of the stereo ones
    stereo = StereoNet(NetConfig(maxdisp=24, feature_width=2, matching_width=2))
    assert list(net.units) == list(stereo.units)
    assert all(count_parameters(net.units[n]) == count_parameters(stereo.units[n]) for n in net.units
               if n.startswith("feature"))
    assert isinstance(net.units["matching_cell0"].edges["0_0"][0], torch.nn.Conv2d)
    supernet = StereoNet(DEPTH, supernet=True)
    assert supernet(left, left).shape == (2, 30, 50)
    with pytest.raises(ValueError, match="task"):
        NetConfig(task="flow")


def test_silog_known_answer_and_scale_invariance_of_its_variance_term():
    target = torch.tensor([[2.0, 4.0], [8.0, 16.0]])
    valid = torch.ones_like(target, dtype=torch.bool)
    # a constant factor c: g = log c everywhere, loss = 10 sqrt((1 - 0.85) log(c)^2)
    loss = silog_loss(target * 2.0, target, valid, max_depth=80.0)
    assert float(loss) == pytest.approx(10 * math.sqrt(0.15) * math.log(2.0), rel=1e-5)
    assert float(silog_loss(target * 2.0, target, valid, 80.0, variance_focus=1.0)) < 1e-4  # fully scale-invariant
    assert float(silog_loss(target, target, valid, 80.0)) < 1e-4
    # pixels beyond max_depth or invalid do not count; none left: zero with a gradient path
    pred = torch.full((2, 2), 3.0, requires_grad=True)
    assert silog_loss(pred, target, valid, max_depth=3.0).item() == pytest.approx(10 * math.sqrt(0.15) * math.log(1.5),
                                                                                 rel=1e-5)
    empty = silog_loss(pred, target, torch.zeros_like(valid), 80.0)
    empty.backward()
    assert empty.item() == 0.0 and pred.grad is not None


def test_depth_meter_is_the_per_image_mean_of_the_metrics_and_names_epe_and_d1():
    rng = np.random.default_rng(0)
    target = rng.uniform(2, 40, (3, 6, 8)).astype(np.float32)
    pred = (target * rng.uniform(0.7, 1.4, target.shape)).astype(np.float32)
    meter = DepthMeter(max_depth=80.0)
    meter.update(torch.from_numpy(pred[:2]), torch.from_numpy(target[:2]))
    meter.update(torch.from_numpy(pred[2:]), torch.from_numpy(target[2:]))
    result = meter.result()
    per_image = [depth_metrics(pred[i:i + 1], target[i:i + 1]) for i in range(3)]
    for key in DepthMeter.KEYS:
        assert result[key] == pytest.approx(np.mean([m[key] for m in per_image]))
    assert result["epe"] == result["rmse"] and result["d1"] == pytest.approx(1 - result["delta1"])
    assert result["images"] == 3
    with pytest.raises(ValueError, match="depth maps"):
        DEPTH_TASK.ground_truth({"disparity": torch.zeros(1, 2, 2), "valid": torch.ones(1, 2, 2)})


def test_kitti_depth_png_round_trip_leaves_far_and_sky_invalid(tmp_path):
    depth = np.array([[1.5, 80.25], [np.inf, 300.0]])
    formats.write_kitti_depth(tmp_path / "d.png", depth)
    read, valid = formats.read_disparity(tmp_path / "d.png", "kitti")
    assert valid.tolist() == [[True, True], [False, False]]  # sky (inf) and beyond 255.996 m
    assert read[valid] == pytest.approx([1.5, 80.25], abs=1 / 512)


def test_the_synthetic_benchmark_writes_depth_consistent_with_its_disparity(tmp_path):
    from ragstereo.data.benchmarks import load_benchmark
    from ragstereo.data.dataset import load_record
    from ragstereo.data.synthetic import RENDER_SIZES

    scene = load_benchmark("synthetic-weather", preset="smoke", progress=False)[0]
    record = scene.train[0]
    assert record.depth is not None and record.unlabelled().depth is None
    sample = load_record(record)
    camera = RENDER_SIZES["smoke"].camera()
    both = sample["valid"] & sample["depth_valid"]
    assert both.float().mean() > 0.5
    # z = f B / d; both are stored to 1/256, so they agree to what the rounding allows
    z = camera.focal * camera.baseline / sample["disparity"][both]
    assert torch.allclose(sample["depth"][both], z, rtol=0.02, atol=0.01)
    assert "depth" not in load_record(record, with_labels=False)
