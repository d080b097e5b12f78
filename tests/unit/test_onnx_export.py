"""ONNX export of a path: the graph answers as the PyTorch path does on pairs whose answer depends on both views."""

import pytest
import torch

from ragstereo.export import check_export, export_model, shifted_pair
from ragstereo.models import OnePath
from ragstereo.nn.network import NetConfig, StereoNet

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")


def _sensitive_net() -> StereoNet:
    """A fresh network whose BatchNorm statistics were taken on textured pairs: unlike one with the
    initial statistics, its disparity depends on the right image (as a trained network's does)."""
    torch.manual_seed(0)
    net = StereoNet(NetConfig(maxdisp=24, feature_width=4, matching_width=4))
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.momentum = None  # a cumulative average over the calibration passes
    generator = torch.Generator().manual_seed(1)
    net.train()
    with torch.no_grad():
        for d in (2, 5, 8):
            net(*shifted_pair((48, 96), d, generator))
    return net.eval()


def test_shifted_pair_is_the_left_view_moved_by_the_disparity():
    left, right = shifted_pair((24, 40), 5, torch.Generator().manual_seed(0))
    assert left.shape == right.shape == (1, 3, 24, 40)
    assert torch.equal(left[..., :35], right[..., 5:])  # the left pixel x is the right pixel x - d


def test_exported_path_uses_the_right_image_as_pytorch_does(tmp_path):
    model = OnePath(_sensitive_net())
    left, right = shifted_pair((48, 96), 6, torch.Generator().manual_seed(2))
    with torch.no_grad():
        moved = (model.forward_scene(0, left, right) - model.forward_scene(0, left, left)).abs().max()
    assert moved > 0.05  # the check below can only see a graph that ignores the right view if this holds
    export_model(model, tmp_path, size=(48, 96))
    worst = check_export(model, tmp_path, [(48, 96), (60, 120)])
    assert worst["model"] < 1e-3, worst
