"""ONNX export of a path: the graph answers as the PyTorch path does on pairs whose answer depends on both views."""

import pytest
import torch

from ragstereo.inference.export import check_export, export_model, shifted_pair
from ragstereo.inference.model import OnePath

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")


def test_shifted_pair_is_the_left_view_moved_by_the_disparity():
    left, right = shifted_pair((24, 40), 5, torch.Generator().manual_seed(0))
    assert left.shape == right.shape == (1, 3, 24, 40)
    assert torch.equal(left[..., 5:], right[..., :35])  # the left pixel x is the right pixel x - d


@pytest.mark.slow
def test_exported_path_uses_the_right_image_as_pytorch_does(tmp_path, sensitive_net):
    model = OnePath(sensitive_net)
    left, right = shifted_pair((48, 96), 6, torch.Generator().manual_seed(2))
    with torch.no_grad():
        moved = (model.forward_scene(0, left, right) - model.forward_scene(0, left, left)).abs().max()
    assert moved > 0.05  # the check below can only see a graph that ignores the right view if this holds
    export_model(model, tmp_path, size=(48, 96))
    worst = check_export(model, tmp_path, [(48, 96), (60, 120)])
    assert worst["model"] < 1e-3, worst
