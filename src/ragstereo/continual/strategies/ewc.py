"""Elastic weight consolidation: fine-tuning with a quadratic penalty that anchors the weights
important to earlier scenes.

Penalty ``sum_i (lambda / 2) F_i (theta_i - theta*_i)^2`` with F the diagonal empirical Fisher of
the stereo loss (the mean over valid pixels of the smooth L1), estimated from per-sample
gradients (batch 1) on training crops of the scene just learned. ``separate`` keeps one
(Fisher, anchor) per earlier scene and sums their penalties; ``online`` keeps one running Fisher
``F <- gamma F + F_new`` anchored at the latest weights. In self-supervised mode the Fisher is
that of the self-supervised loss.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Iterable

import torch

from ragstereo.continual.strategies.finetune import LossTerm, SingleNetwork
from ragstereo.data.benchmarks import Scene
from ragstereo.inference.model import model_tensors
from ragstereo.train.trainer import batch_stream, stereo_loss, to_device

Anchor = tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]  # (Fisher, weights) by parameter name


def diagonal_fisher(model: torch.nn.Module,
                    sample_losses: Iterable[Callable[[], torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Mean over samples of the squared gradient of each sample's loss, per trainable parameter."""
    params = {n: p for n, p in model.named_parameters() if p.requires_grad}
    fisher = {n: torch.zeros_like(p) for n, p in params.items()}
    count = 0
    for loss_fn in sample_losses:
        model.zero_grad(set_to_none=True)
        loss_fn().backward()
        for n, p in params.items():
            if p.grad is not None:
                fisher[n] += p.grad.detach() ** 2
        count += 1
    model.zero_grad(set_to_none=True)
    return {n: f / max(count, 1) for n, f in fisher.items()}


def ewc_penalty(model: torch.nn.Module, anchors: list[Anchor], lam: float) -> torch.Tensor:
    """``sum over anchors and parameters of (lam / 2) F (theta - theta*)^2``."""
    params = dict(model.named_parameters())
    total = next(iter(params.values())).new_zeros(())
    for fisher, weights in anchors:
        for n, f in fisher.items():
            total = total + (f * (params[n] - weights[n]) ** 2).sum()
    return 0.5 * lam * total


EWC_MODES = ("separate", "online")


@dataclass(frozen=True)
class EWCSettings:
    """EWC's settings, from the preset's ``baselines`` section (``ewc_lambda``, ``ewc_mode``,
    ``ewc_gamma``, ``fisher_samples``)."""

    lam: float
    mode: str
    gamma: float
    fisher_samples: int

    def __post_init__(self):
        if self.mode not in EWC_MODES:
            raise ValueError(f"unknown EWC mode {self.mode!r}; use separate or online")

    @classmethod
    def from_preset(cls, preset) -> "EWCSettings":
        b = preset.baselines
        return cls(b.ewc_lambda, b.ewc_mode, b.ewc_gamma, b.fisher_samples)


class EWC(SingleNetwork):
    name = "ewc"
    settings_type = EWCSettings

    def __init__(self, context):
        super().__init__(context)
        self.anchors: list[Anchor] = []

    def loss_terms(self, scene: Scene, index: int) -> list[LossTerm]:
        lam = self.settings.lam
        return [lambda batch, pred: ewc_penalty(self.net, self.anchors, lam)] if self.anchors else []

    def after_scene(self, scene: Scene, index: int) -> dict:
        fisher = self.fisher(scene, self.seed_of(index, "fisher"))
        weights = {n: p.detach().clone() for n, p in self.net.named_parameters()}
        if self.settings.mode == "online" and self.anchors:
            old, _ = self.anchors[0]
            self.anchors = [({n: self.settings.gamma * old[n] + f for n, f in fisher.items()}, weights)]
        else:
            self.anchors.append((fisher, weights))
        return {"fisher_mean": float(torch.cat([f.flatten() for f in fisher.values()]).mean())}

    def fisher(self, scene: Scene, seed: int) -> dict[str, torch.Tensor]:
        """Diagonal Fisher on ``fisher_samples`` training crops of ``scene`` (train-mode BN off)."""
        ctx = self.context
        config = replace(self.view.train_config(), batch_size=1)
        batches = batch_stream(self.view.train_records(scene.train), config, seed, config.supervision == "supervised")
        self.net.eval()  # BatchNorm with its running statistics: the model as it will be used

        def one(batch):
            batch = to_device(batch, ctx.device)
            return lambda: stereo_loss(self.net(batch["left"], batch["right"]), batch, config, self.net.config)

        return diagonal_fisher(self.net, (one(next(batches)) for _ in range(self.settings.fisher_samples)))

    def state(self):
        description, tensors = super().state()
        for k, (fisher, weights) in enumerate(self.anchors):
            tensors.update({f"strategy.ewc.{k}.fisher.{n}": f for n, f in fisher.items()})
            tensors.update({f"strategy.ewc.{k}.weights.{n}": w for n, w in weights.items()})
        return {**description, "ewc_anchors": len(self.anchors)}, tensors

    def load_state(self, description, tensors):
        super().load_state(description, model_tensors(tensors))
        self.anchors = []
        for k in range(description.get("ewc_anchors", 0)):
            def pick(part, prefix=f"strategy.ewc.{k}."):
                head = f"{prefix}{part}."
                return {n[len(head):]: v.to(self.context.device) for n, v in tensors.items() if n.startswith(head)}

            self.anchors.append((pick("fisher"), pick("weights")))
