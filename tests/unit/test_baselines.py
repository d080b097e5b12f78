"""Known answers for the baselines' pieces: EWC's Fisher and penalty, iCaRL's herding, the
distillation of iCaRL and Expert Gate, MoE gating."""

import pytest
import torch

from ragstereo.continual.strategies.distillation import distillation_loss, frozen_teacher
from ragstereo.continual.strategies.ewc import diagonal_fisher, ewc_penalty
from ragstereo.continual.strategies.icarl import herding
from ragstereo.nn.mixture import MixtureOfExperts, cv_squared
from ragstereo.nn.network import NetConfig, StereoNet


class Scalar(torch.nn.Module):
    def __init__(self, w):
        super().__init__()
        self.w = torch.nn.Parameter(torch.tensor(float(w)))


def test_diagonal_fisher_is_the_mean_squared_per_sample_gradient():
    model = Scalar(2.0)
    data = [(1.0, 1.0), (2.0, 0.0), (-1.0, 3.0)]
    # loss_i = (w x - y)^2, gradient 2 x (w x - y): 2, 16, 10
    fisher = diagonal_fisher(model, [lambda x=x, y=y: (model.w * x - y) ** 2 for x, y in data])
    assert fisher["w"].item() == pytest.approx((4 + 256 + 100) / 3)
    assert model.w.grad is None


def test_ewc_penalty_known_value_and_gradient():
    model = Scalar(3.0)
    anchors = [({"w": torch.tensor(2.0)}, {"w": torch.tensor(1.0)}),   # 2 * (3 - 1)^2 = 8
               ({"w": torch.tensor(0.5)}, {"w": torch.tensor(5.0)})]   # 0.5 * (3 - 5)^2 = 2
    penalty = ewc_penalty(model, anchors, lam=10.0)
    assert penalty.item() == pytest.approx(0.5 * 10 * (8 + 2))
    penalty.backward()
    # d/dw = lam * sum F (w - w*) = 10 * (2 * 2 + 0.5 * -2)
    assert model.w.grad.item() == pytest.approx(30.0)


def test_herding_picks_the_points_that_keep_the_mean():
    f = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -0.2]])
    # normalised mean is closest to (1,1)/sqrt2 first; then the pair mean closest to the mean
    order = herding(f, 4)
    assert order[0] == 2
    assert sorted(order) == [0, 1, 2, 3]
    normed = torch.nn.functional.normalize(f, dim=1)
    mean = normed.mean(0)
    # the second choice minimises the distance of the running mean over the remaining ones
    best = min((i for i in range(4) if i != 2), key=lambda i: float(((mean - (normed[2] + normed[i]) / 2) ** 2).sum()))
    assert order[1] == best
    assert herding(f, 2) == order[:2]  # shrinking memory keeps a prefix


def test_distillation_is_zero_for_the_same_weights_whatever_the_running_statistics():
    torch.manual_seed(0)
    net = StereoNet(NetConfig(maxdisp=12, feature_width=2, matching_width=2))
    for module in net.modules():  # running statistics of another domain than the batch's
        if isinstance(module, torch.nn.BatchNorm2d | torch.nn.BatchNorm3d):
            module.running_mean.fill_(3.0)
            module.running_var.fill_(0.1)
    teacher = frozen_teacher(net)
    running = {k: v.clone() for k, v in teacher.state_dict().items() if "running" in k}
    batch = {"left": torch.rand(2, 3, 24, 48), "right": torch.rand(2, 3, 24, 48)}
    loss = distillation_loss(teacher, weight=1.0)
    pred = net.train()(batch["left"], batch["right"])  # the student in training mode, as the trainer has it
    assert loss(batch, pred).item() == pytest.approx(0.0, abs=1e-6)
    # an eval-mode teacher (running statistics) would not be: the failure this guards against
    assert distillation_loss(net.eval(), 1.0)(batch, pred.detach()).item() > 1e-3
    assert all(torch.equal(v, teacher.state_dict()[k]) for k, v in running.items())  # records nothing
    assert not any(p.requires_grad for p in teacher.parameters())
    # the student's drift is what it measures, with the weight as the scale
    with torch.no_grad():
        next(net.parameters()).add_(0.5)
    moved = net.train()(batch["left"], batch["right"])
    assert distillation_loss(teacher, 2.0)(batch, moved).item() == pytest.approx(
        2 * torch.nn.functional.smooth_l1_loss(moved, teacher(batch["left"], batch["right"])).item())
    assert loss(batch, moved).item() > 0


def test_moe_gate_starts_uniform_over_top_k_and_mixes_experts():
    moe = MixtureOfExperts(NetConfig(maxdisp=24, feature_width=2, matching_width=2), experts=3, k=2).eval()
    left = torch.rand(2, 3, 24, 48)
    gates = moe.gates(left)
    assert ((gates > 0).sum(1) == 2).all() and torch.allclose(gates.sum(1), torch.ones(2))
    assert torch.allclose(gates[gates > 0], torch.full((4,), 0.5))  # zero-initialised gate weights
    with torch.no_grad():
        out = moe(left, left)
        chosen = (gates[0] > 0).nonzero()[:, 0].tolist()
        want = sum(0.5 * moe.bank.forward_scene(e, left[:1], left[:1]) for e in chosen)
    assert torch.allclose(out[:1], want, atol=1e-6)
    assert cv_squared(torch.tensor([1.0, 1.0, 1.0])).item() == 0.0


def test_each_baseline_reads_its_own_settings_and_a_bad_one_fails_at_the_start():
    from dataclasses import replace

    from ragstereo.continual.strategies import STRATEGIES, StrategyContext
    from ragstereo.continual.strategies.ewc import EWCSettings
    from ragstereo.continual.presets import get_preset

    preset = get_preset("smoke")
    preset = replace(preset, baselines=replace(preset.baselines, ewc_lambda=7.0, memory=0.25, moe_k=1,
                                               relatedness=0.5))
    built = {name: STRATEGIES[name](StrategyContext(preset, torch.device("cpu"), progress=False))
             for name in ("ewc", "icarl", "expert-gate", "moe")}
    assert built["ewc"].settings.lam == 7.0 and built["icarl"].settings.memory == 0.25
    assert built["moe"].settings.k == 1 and built["expert-gate"].settings.relatedness == 0.5
    assert built["expert-gate"].settings.gate.lam == 0.0  # the gate is the autoencoder without the contrastive term
    assert STRATEGIES["finetune"](StrategyContext(preset, torch.device("cpu"), progress=False)).settings is None
    with pytest.raises(ValueError, match="EWC mode"):  # before any training, not after the first scene
        STRATEGIES["ewc"](StrategyContext(replace(preset, baselines=replace(preset.baselines, ewc_mode="x")),
                                          torch.device("cpu"), progress=False))
    assert EWCSettings.from_preset(preset).mode == "separate"
