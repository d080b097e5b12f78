"""One base network trained scene after scene: the template of fine-tuning, EWC, iCaRL and joint
training, and incremental fine-tuning itself (it forgets). In self-supervised mode the network
starts from weights pre-trained on the proxy source."""

from __future__ import annotations

from typing import Callable

import torch

from ragstereo.continual.strategies.base import Strategy, StrategyContext
from ragstereo.data.benchmarks import Scene
from ragstereo.nn.genotype import Genotype
from ragstereo.nn.network import NetConfig, StereoNet, count_parameters


# (batch, predicted disparity) -> a loss added to the stereo loss of every step
LossTerm = Callable[[dict, torch.Tensor], torch.Tensor]


def sum_of(terms: list[LossTerm]) -> LossTerm | None:
    """One extra loss from several terms (None without any; a single term as it is)."""
    if len(terms) <= 1:
        return terms[0] if terms else None
    return lambda batch, pred: sum(term(batch, pred) for term in terms)


class SingleNetwork(Strategy):
    """One base network trained scene after scene.

    :meth:`learn` is a template: pre-train on the proxy before the first scene (self mode only),
    train on :meth:`scene_records` with the :meth:`loss_terms` added to the stereo loss, then
    :meth:`after_scene`, whose facts join the scene's log. A method is its hooks: EWC adds its
    penalty and estimates the Fisher after each scene; iCaRL replays exemplars, distils from the
    network as it was before the scene and herds new exemplars after it.
    """

    def __init__(self, context: StrategyContext):
        super().__init__(context)
        self.net = self.initialise(StereoNet(context.preset.net)).to(context.device)

    def learn(self, scene: Scene, index: int) -> dict:
        if index == 0:
            self.pretrain_on_proxy(self.net)
        extra = sum_of(self.loss_terms(scene, index))
        result = self.fit(self.net, self.scene_records(scene), self.view.val_records([scene]), f"train {scene.name}",
                          self.seed_of(index, "train"), extra_loss=extra)
        info = {"val": result["val"], **self.after_scene(scene, index)}
        self.scenes.append(scene.name)
        self.net.eval()
        return info

    def scene_records(self, scene: Scene) -> list:
        """The pairs a scene is trained on (iCaRL: with the exemplars of earlier scenes)."""
        return list(scene.train)

    def loss_terms(self, scene: Scene, index: int) -> list[LossTerm]:
        """Terms added to the stereo loss while learning ``scene`` (EWC's penalty, distillation)."""
        return []

    def after_scene(self, scene: Scene, index: int) -> dict:
        """Work after a scene was trained (EWC's Fisher, iCaRL's herding); returns facts for its log."""
        return {}

    def predict(self, left, right, scene=None):
        return self.net(left, right)

    def state(self):
        return ({"type": "stereonet", "config": self.net.config.to_dict(), "genotype": self.net.genotype.to_dict(),
                 "scenes": self.scenes}, self.net.state_dict())

    def load_state(self, description, tensors):
        self.net = StereoNet(NetConfig.from_dict(description["config"]),
                             Genotype.from_dict(description["genotype"])).to(self.context.device)
        self.net.load_state_dict(tensors)
        self.net.eval()
        self.scenes = list(description["scenes"])

    def parameter_counts(self):
        # ARR counts frozen units reused intact; fine-tuning overwrites its one network, so none
        n = count_parameters(self.net)
        return {"total": n, "per_scene": [n] * len(self.scenes), "reused": [0] * len(self.scenes)}


class Finetune(SingleNetwork):
    """Incremental fine-tuning: the template with no hooks."""

    name = "finetune"
    tasks = ("stereo", "depth", "detection")
