"""Per-pair self-supervised refinement (``predict --refine``): it adapts, it answers, it leaves the model as it was."""

import pytest
import torch

from ragstereo.inference.adaptation import refined
from ragstereo.inference.export import shifted_pair
from ragstereo.tasks.losses import self_supervised_loss


def _pair(disparity=5):
    return shifted_pair((36, 72), disparity, torch.Generator().manual_seed(3))


class ConstantDisparity(torch.nn.Module):
    """One weight: the disparity answered everywhere."""

    def __init__(self, value: float):
        super().__init__()
        self.value = torch.nn.Parameter(torch.tensor(value))

    def forward(self, left, right):
        return self.value.expand(left.shape[0], *left.shape[2:])


def test_no_steps_is_the_predictor_itself(sensitive_net):
    assert refined(sensitive_net, sensitive_net, 0) is sensitive_net


def test_it_finds_the_shift_of_the_pair_and_restores_the_weight():
    left, right = _pair(5)
    model = ConstantDisparity(4.0)
    answer = refined(model, model, 40, lr=0.1)(left, right)
    assert answer.shape == (1, 36, 72) and not answer.requires_grad
    assert abs(float(answer.mean()) - 5.0) < 0.15  # from 4 px off by 1 to the pair's 5 px
    assert float(self_supervised_loss(answer, left, right)) < float(self_supervised_loss(model(left, right), left, right))
    assert float(model.value) == 4.0


def test_a_stereo_network_answers_and_keeps_every_weight_and_mode(sensitive_net, weight_hashes):
    left, right = _pair()
    before = weight_hashes(sensitive_net)
    with torch.no_grad():
        plain = sensitive_net(left, right)
    answer = refined(sensitive_net, sensitive_net, 2, lr=1e-3)(left, right)
    assert answer.shape == plain.shape and not torch.equal(answer, plain)
    assert weight_hashes(sensitive_net) == before and not sensitive_net.training
    with torch.no_grad():  # the model answers as before the refinement
        assert torch.equal(sensitive_net(left, right), plain)


def test_each_pair_starts_from_the_saved_weights(sensitive_net):
    left, right = _pair()
    run = refined(sensitive_net, sensitive_net, 2, lr=1e-3)
    assert torch.equal(run(left, right), run(left, right))


def test_it_runs_under_inference_mode_as_the_commands_call_it(sensitive_net, weight_hashes):
    left, right = _pair()
    before = weight_hashes(sensitive_net)
    with torch.inference_mode():
        answer = refined(sensitive_net, sensitive_net, 2)(left, right)
    assert torch.isfinite(answer).all() and weight_hashes(sensitive_net) == before
    assert all(p.requires_grad for p in sensitive_net.parameters())


@pytest.mark.parametrize("steps, lr, message", [(-1, 1e-3, "whole number"), (1.5, 1e-3, "whole number"),
                                                (2, 0.0, "learning rate"), (2, float("nan"), "learning rate")])
def test_bad_settings_are_refused(sensitive_net, steps, lr, message):
    with pytest.raises(ValueError, match=message):
        refined(sensitive_net, sensitive_net, steps, lr)


def test_with_a_target_it_moves_to_the_target_on_its_mask_only():
    left, right = _pair(5)  # the views say 5 px; the target says 7 where its mask holds
    model = ConstantDisparity(4.0)
    disparity = torch.full((1, 36, 72), 7.0)
    mask = torch.zeros((1, 36, 72), dtype=torch.bool)
    mask[:, :, :36] = True
    disparity[:, :, 36:] = 100.0  # off the mask: ignored
    answer = refined(model, model, 60, lr=0.1, target=(disparity, mask))(left, right)
    assert abs(float(answer.mean()) - 7.0) < 0.15 and float(model.value) == 4.0
    with torch.inference_mode():  # as evaluate calls it: the target made under inference mode too
        goal = (torch.full((1, 36, 72), 7.0), torch.ones((1, 36, 72), dtype=torch.bool))
        assert abs(float(refined(model, model, 60, lr=0.1, target=goal)(left, right).mean()) - 7.0) < 0.15


def test_the_polished_target_is_resized_to_the_network_and_masked_where_sgbm_agrees():
    import numpy as np

    from ragstereo.inference.adaptation import AGREE_PX, polished_target

    polished = np.full((8, 16), 10.0, np.float32)
    classical = np.full((8, 16), 10.0 + AGREE_PX / 2, np.float32)  # agrees on the left half
    classical[:, 8:12] = 0.0  # rejected
    classical[:, 12:] = 10.0 + 2 * AGREE_PX  # disagrees
    disparity, mask = polished_target(polished, classical, (4, 8))  # the network runs at half size
    assert disparity.shape == mask.shape == (1, 4, 8) and mask.dtype == torch.bool
    assert torch.allclose(disparity, torch.full((1, 4, 8), 5.0))  # in the network's px
    assert mask[0, :, :4].all() and not mask[0, :, 4:].any()
    up, up_mask = polished_target(polished, classical, (16, 32))  # or at twice the size
    assert torch.allclose(up, torch.full((1, 16, 32), 20.0)) and up_mask[0, :, :16].all() and not up_mask[0, :, 16:].any()
