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
