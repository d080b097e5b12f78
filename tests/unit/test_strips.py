"""Large pairs in horizontal strips: the plan fits the memory, the stitching covers every row once."""

import pytest
import torch

from ragstereo.inference.export import shifted_pair
from ragstereo.inference.model import OnePath
from ragstereo.inference.tiling import STRIP_OVERLAP, forward_in_strips, plan_strips
from ragstereo.nn.network import NetConfig, inference_bytes


class PixelNet(torch.nn.Module):
    """A per-pixel 'disparity' (no context at all): strips must reproduce it exactly."""

    config = NetConfig(maxdisp=24, feature_width=4, matching_width=4)

    def forward(self, left, right):
        return left.mean(1) - 0.5 * right.mean(1) + torch.arange(left.shape[3], dtype=left.dtype)


def test_plan_runs_whole_what_fits_and_the_tallest_fitting_strips_otherwise():
    config = NetConfig(maxdisp=24, feature_width=4, matching_width=4)
    h, w = 2400, 400
    assert plan_strips(config, h, w, memory=inference_bytes(config, h, w)) is None
    budget = inference_bytes(config, h, w) // 3
    rows = plan_strips(config, h, w, memory=budget)
    assert rows % config.stride == 0 and rows < h
    assert inference_bytes(config, rows + 2 * STRIP_OVERLAP, w) <= budget
    assert inference_bytes(config, rows + config.stride + 2 * STRIP_OVERLAP, w) > budget  # the tallest that fits
    assert plan_strips(config, h, w, rows=100) == 100 and plan_strips(config, h, w, rows=h) is None
    with pytest.raises(ValueError, match="even in strips"):
        plan_strips(config, h, w, memory=1000)
    with pytest.raises(ValueError, match="max-pixels"):
        plan_strips(config, h, w, max_pixels=h * w - 1)


def test_stream_size_check_refuses_what_predict_would_split(monkeypatch):
    from ragstereo.inference import tiling as models

    config = NetConfig(maxdisp=24, feature_width=4, matching_width=4)
    h, w = 2400, 400
    monkeypatch.setattr(models, "available_memory", lambda: inference_bytes(config, h, w))
    models.check_size(config, h, w, None)  # fits whole
    with pytest.raises(ValueError, match="max-pixels"):
        models.check_size(config, h, w, h * w - 1)
    monkeypatch.setattr(models, "available_memory", lambda: inference_bytes(config, h, w) // 3)
    with pytest.raises(ValueError, match="GB are available; resize it"):
        models.check_size(config, h, w, None)


@pytest.mark.parametrize("rows", [7, 12, 50, 64])
def test_strips_cover_every_row_once(rows):
    model = OnePath(PixelNet())
    left, right = torch.rand(2, 1, 3, 64, 30, generator=torch.Generator().manual_seed(0))
    assert torch.equal(forward_in_strips(model, left, right, rows, overlap=5), model(left, right))


def test_strips_of_a_network_agree_with_the_whole_pair(sensitive_net):
    model = OnePath(sensitive_net)
    left, right = shifted_pair((480, 96), 6, torch.Generator().manual_seed(2))
    with torch.no_grad():
        whole = model(left, right)
        assert (whole - model(left, left)).abs().mean() > 0.05  # the answer depends on the pair
        strips = forward_in_strips(model, left, right, 48)
    assert strips.shape == whole.shape
    diff = (strips - whole).abs()
    assert diff.max() < 0.01, diff.max()  # the overlap covers what each answered row sees
