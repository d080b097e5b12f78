"""Running a network on a resized pair (``predict --scale``, ``evaluate --scale``)."""

import numpy as np
import pytest
import torch

from ragstereo.cli.inference import saturation_hint
from ragstereo.inference.tiling import rescaled


def _recording(value: float, seen: list):
    def predict(left, right):
        seen.append(tuple(left.shape[-2:]))
        return torch.full((left.shape[0], *left.shape[-2:]), value)

    return predict


def test_scale_one_is_the_predictor_itself():
    predict = _recording(1.0, [])
    assert rescaled(predict, 1.0) is predict


def test_the_network_sees_the_resized_pair_and_answers_at_the_input_size():
    seen = []
    left = torch.rand(2, 3, 24, 40)
    out = rescaled(_recording(3.0, seen), 0.5)(left, left)
    assert seen == [(12, 20)] and out.shape == (2, 24, 40)
    assert torch.allclose(out, torch.full_like(out, 6.0))  # 3 px at half width are 6 px at the input's


def test_depth_is_not_multiplied():
    out = rescaled(_recording(2.5, []), 0.5, disparity=False)(torch.rand(1, 3, 24, 40), torch.rand(1, 3, 24, 40))
    assert torch.allclose(out, torch.full_like(out, 2.5))


def test_the_width_ratio_is_the_rounded_one():
    seen = []
    out = rescaled(_recording(1.0, seen), 0.3)(torch.rand(1, 3, 10, 25), torch.rand(1, 3, 10, 25))
    assert seen == [(3, 8)]  # round(7.5) = 8 (banker's rounding of Python)
    assert torch.allclose(out, torch.full_like(out, 25 / 8))


def test_a_shifted_ramp_keeps_its_disparity():
    """A predictor that answers the true disparity of the pair it gets (the shift of a ramp): the
    answer at the input size is the input pair's shift."""
    w = 48
    ramp = torch.arange(w, dtype=torch.float32).expand(1, 3, 16, w).contiguous()
    shift = 4.0

    def oracle(left, right):  # left = ramp, right = ramp + shift, both as resized: the shift in its pixels
        return (right - left)[:, 0] * left.shape[-1] / w

    out = rescaled(oracle, 0.5)(ramp, ramp + shift)
    assert torch.allclose(out[:, :, 2:-2], torch.full_like(out[:, :, 2:-2], shift), atol=1e-4)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_a_scale_not_above_zero_is_refused(scale):
    with pytest.raises(ValueError, match="above 0"):
        rescaled(_recording(1.0, []), scale)


def test_the_saturation_hint_names_a_smaller_scale_only_when_many_pixels_are_at_the_limit():
    assert saturation_hint(np.zeros((10, 10)), 36.0, 1.0) == ""
    disp = np.zeros((10, 10))
    disp[:5] = 35.0
    hint = saturation_hint(disp, 36.0, 1.0)
    assert "50.0 %" in hint and "--scale 0.5" in hint and "36 px" in hint
