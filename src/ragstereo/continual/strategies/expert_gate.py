"""Expert Gate: one base network (expert) per scene and an autoencoder gate that picks one.

For each new scene its autoencoder is fitted first (the plain one: no contrastive term) on the
first expert's frozen Feature Net features, which never change after the first scene (the same
representation as RAG's router; the original uses ImageNet AlexNet features, which cannot be
downloaded here). The relatedness to earlier scene a, from reconstruction errors on the new
scene's held-out pairs, is ``Rel = 1 - (Er_a - Er_new) / Er_new``; the most related expert
initialises the new one, which trains with learning-without-forgetting distillation (smooth L1
to the related expert's disparities, weight ``distill_weight``) when ``Rel`` exceeds
``relatedness`` and by plain fine-tuning otherwise. At test time the gate runs only the expert
whose autoencoder reconstructs the frame best (the argmax of the softmax of negative errors).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

from ragstereo.continual.strategies.base import Strategy
from ragstereo.continual.strategies.distillation import distillation_loss, frozen_teacher
from ragstereo.data.benchmarks import Scene
from ragstereo.inference.model import ScenePaths, load_routers, model_tensors, router_state
from ragstereo.nn.experts import ExpertBank
from ragstereo.nn.network import StereoNet, count_parameters
from ragstereo.router.features import scene_features
from ragstereo.router.router import SceneRouter


@dataclass(frozen=True)
class ExpertGateSettings:
    """Expert Gate's settings, from the preset's ``baselines`` (``relatedness``, ``distill_weight``)
    and ``router`` sections (the gate is the router's autoencoder without the contrastive term)."""

    relatedness: float     # distil from the most related expert above this, fine-tune it below
    distill_weight: float
    gate: object           # router.RouterConfig with lam 0

    @classmethod
    def from_preset(cls, preset) -> "ExpertGateSettings":
        return cls(preset.baselines.relatedness, preset.baselines.distill_weight, replace(preset.router, lam=0.0))


class ExpertGate(Strategy):
    name = "expert-gate"
    tasks = ("stereo", "depth", "detection")
    settings_type = ExpertGateSettings

    def __init__(self, context):
        super().__init__(context)
        self.bank = ExpertBank(context.preset.net).to(context.device)
        self.gate: SceneRouter | None = None

    def _paths(self) -> ScenePaths:
        return ScenePaths(self.bank, self.scenes, {"expert-gate": self.gate} if self.gate else {})

    def learn(self, scene: Scene, index: int) -> dict:
        ctx, cfg = self.context, self.settings
        self.bank.requires_grad_(False)
        info = {}
        if index == 0:
            net = self.initialise(StereoNet(ctx.preset.net)).to(ctx.device)
            self.bank.add(net)
            self.pretrain_on_proxy(net)
            result = self._train(net, scene, index, None)
            train_f, held_f = scene_features(self._paths().features(), scene, ctx.device)
            self.gate = SceneRouter(train_f.shape[1], cfg.gate).to(ctx.device)
            info["gate"] = self.gate.add_scene(train_f, held_f, self.seed_of(index, "router"))
        else:
            train_f, held_f = scene_features(self._paths().features(), scene, ctx.device)
            info["gate"] = self.gate.add_scene(train_f, held_f, self.seed_of(index, "router"))
            errors = self.gate.errors(held_f if len(held_f) else train_f).mean(0)
            relatedness = 1 - (errors[:-1] - errors[-1]) / errors[-1]
            source = int(relatedness.argmax())
            net = copy.deepcopy(self.bank.experts[source]).requires_grad_(True)
            teacher = None
            if float(relatedness[source]) > cfg.relatedness:
                teacher = frozen_teacher(self.bank.experts[source])
            result = self._train(net, scene, index, teacher)
            self.bank.add(net)
            info.update(relatedness=relatedness.tolist(), initialised_from=self.scenes[source],
                        distilled=teacher is not None)
        net.eval()
        self.scenes.append(scene.name)
        return {"val": result["val"], **info}

    def _train(self, net: StereoNet, scene: Scene, index: int, teacher: StereoNet | None) -> dict:
        lwf = None if teacher is None else distillation_loss(teacher, self.settings.distill_weight)
        return self.fit(net, scene.train, self.view.val_records([scene]), f"train {scene.name}", self.seed_of(index, "train"),
                        extra_loss=lwf)

    def predict(self, left, right, scene=None):
        return self._paths()(left, right, scene)

    def routers(self):
        paths = self._paths()
        return {"expert-gate": lambda left: paths.route(left).scene} if self.gate else {}

    def state(self):
        routers, tensors = router_state({"expert-gate": self.gate} if self.gate else {})
        return ({"type": "experts", **self.bank.structure(), "scenes": self.scenes, "routers": routers},
                {**self.bank.state_dict(), **tensors})

    def load_state(self, description, tensors):
        self.bank = ExpertBank.from_structure(description).to(self.context.device)
        self.bank.load_state_dict(model_tensors(tensors))
        self.bank.requires_grad_(False).eval()
        self.scenes = list(description["scenes"])
        routers = load_routers(description.get("routers", {}), tensors)
        self.gate = routers["expert-gate"].to(self.context.device) if routers else None

    def parameter_counts(self):
        per = [count_parameters(e) for e in self.bank.experts]
        return {"total": count_parameters(self.bank), "per_scene": per, "reused": [0] * len(per)}
