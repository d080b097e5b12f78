"""Incremental fine-tuning: one base network trained on each scene in turn (forgets). In
self-supervised mode it starts from weights pre-trained on the proxy source."""

from __future__ import annotations

from ragstereo.continual.strategies.base import Strategy, StrategyContext
from ragstereo.data.benchmarks import Scene
from ragstereo.nn.genotype import Genotype
from ragstereo.nn.network import NetConfig, StereoNet, count_parameters


class Finetune(Strategy):
    name = "finetune"

    def __init__(self, context: StrategyContext):
        super().__init__(context)
        self.net = StereoNet(context.preset.net).to(context.device)

    def learn(self, scene: Scene, index: int) -> dict:
        if index == 0:
            self.pretrain_on_proxy(self.net)
        result = self.fit(self.net, scene.train, self.val_records(scene), f"train {scene.name}",
                          self.seed_of(index, "train"))
        self.scenes.append(scene.name)
        self.net.eval()
        return {"val": result["val"]}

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
