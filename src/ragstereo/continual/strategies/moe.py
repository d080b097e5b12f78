"""Mixture of experts: one base network per scene and a noisy top-k gate, trained jointly on all
scenes (see :mod:`ragstereo.nn.mixture`). Like joint training it sees every scene's data at
once and trains when the last scene arrives, for steps per scene x scenes."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ragstereo.continual.strategies.base import Strategy
from ragstereo.continual.strategies.joint import union
from ragstereo.data.benchmarks import Scene
from ragstereo.data.dataset import load_record
from ragstereo.nn.mixture import MixtureOfExperts
from ragstereo.nn.network import count_parameters
from ragstereo.data.transforms import colour_statistics


@dataclass(frozen=True)
class MoESettings:
    """The mixture's settings, from the preset's ``baselines`` section (``moe_k``, ``moe_balance``)."""

    k: int            # experts per frame
    balance: float    # weight of the importance and load-balancing losses

    @classmethod
    def from_preset(cls, preset) -> "MoESettings":
        return cls(preset.baselines.moe_k, preset.baselines.moe_balance)


class MoE(Strategy):
    name = "moe"
    sees_all_scenes = True
    settings_type = MoESettings

    def __init__(self, context):
        super().__init__(context)
        self.model: MixtureOfExperts | None = None

    def begin(self, stream):
        super().begin(stream)
        if self.model is None:
            self.model = MixtureOfExperts(self.context.preset.net, len(stream), self.settings.k, self.settings.balance)
            for expert in self.model.bank.experts:
                self.initialise(expert)
            self.model.to(self.context.device)

    def learn(self, scene: Scene, index: int) -> dict:
        self.scenes.append(scene.name)
        if index < len(self.stream) - 1:
            return {"deferred": "the mixture trains when the last scene arrives"}
        model = self.model
        train = union(self.stream, "train")
        with torch.no_grad():  # standardise the gate's input with the training images' statistics
            stats = torch.cat([colour_statistics(load_record(r, with_labels=False)["left"][None]) for r in train])
            model.feature_mean.copy_(stats.mean(0))
            model.feature_std.copy_(stats.std(0).clamp_min(1e-6))
        if self.pretrain_on_proxy(model.bank.experts[0]) is not None:
            for expert in model.bank.experts[1:]:  # every expert starts from the proxy weights
                expert.load_state_dict(model.bank.experts[0].state_dict())
        steps = self.view.train_config().steps * len(self.stream)
        val = self.view.val_records(self.stream)
        result = self.fit(model, train, val, f"train moe ({len(self.stream)} experts)", self.seed_of("train"),
                          steps=steps, extra_loss=lambda batch, pred: model.balance_loss)
        model.eval()
        return {"val": result["val"], "steps": steps}

    def predict(self, left, right, scene=None):
        return self.model(left, right)

    def state(self):
        return {"type": "moe", **self.model.structure(), "scenes": self.scenes}, self.model.state_dict()

    def load_state(self, description, tensors):
        self.model = MixtureOfExperts.from_structure(description).to(self.context.device)
        self.model.load_state_dict(tensors)
        self.model.eval()
        self.scenes = list(description["scenes"])

    def parameter_counts(self):
        n = count_parameters(self.model)
        return {"total": n, "per_scene": [n] * len(self.scenes), "reused": [0] * len(self.scenes)}
