"""RAG: task-specific cell search, reusable network growth, and training of the new units only.

For scene t: search its cells on the supernet (or take the base genotype when the search is off),
then, from the second scene on, grow the network over the frozen units of earlier scenes, and
finally train the new units of the scene's path. Earlier scenes' paths only hold frozen units,
so their outputs never change (backward transfer exactly 0).

After a scene is learned, its autoencoder is added to two routers over the same frozen
features (see :mod:`ragstereo.router`): ``scene-router`` (with the scene contrastive loss, used
by :meth:`RAG.predict`) and ``expert-gate`` (the plain autoencoder, for the comparison).
"""

from __future__ import annotations

from dataclasses import replace

from ragstereo.continual.strategies.base import Strategy, StrategyContext
from ragstereo.data.benchmarks import Scene
from ragstereo.nn.genotype import BASE_GENOTYPE
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.network import StereoNet, count_parameters
from ragstereo.search.cells import search_cells
from ragstereo.search.growth import grow
from ragstereo.models import ScenePaths, load_routers, router_state
from ragstereo.router.features import scene_features
from ragstereo.router.router import SceneRouter
from ragstereo.training import Trainer


class RAG(Strategy):
    name = "rag"

    def __init__(self, context: StrategyContext):
        super().__init__(context)
        self.model = GrowingNet(context.preset.net).to(context.device)
        self.base_params = count_parameters(StereoNet(context.preset.net))
        self.logs: list[dict] = []
        self.scene_routers: dict[str, SceneRouter] = {}

    def learn(self, scene: Scene, index: int) -> dict:
        ctx, preset = self.context, self.context.preset
        seed = ctx.seed * 1000 + index
        if preset.search.epochs > 0:
            genotype, search_log = search_cells(scene.train, scene.val, preset.net, preset.train, preset.search,
                                                ctx.device, seed, ctx.logger, ctx.progress, f"search {scene.name}")
        else:
            genotype, search_log = BASE_GENOTYPE, None
        self.model.freeze_all()
        self.model.scene_genotypes.append(genotype)
        if index == 0 or preset.growth.epochs == 0:  # nothing to reuse, or growth switched off
            path = [self.model.add_unit(name, unit.to(ctx.device), index, len(self.model.scene_genotypes) - 1)
                    for name, unit in self.model.new_units(genotype).items()]
            growth_log = None
        else:
            path, growth_log = grow(self.model, genotype, index, scene.train, scene.val, preset.train, preset.growth,
                                    self.base_params, ctx.device, seed, ctx.logger, ctx.progress,
                                    f"growth {scene.name}")
        self.model.paths.append(path)
        new = [self.model.banks[name][i] for name, i in zip(self.model.layers, path)
               if self.model.owners[name][i] == index]
        result = {}
        if new:
            trainer = Trainer(self.model, lambda l, r: self.model.forward_path(path, l, r),
                              [p for unit in new for p in unit.parameters()], scene.train, preset.train,
                              preset.net.maxdisp, ctx.device, seed, ctx.logger,
                              lambda: self.model.train_only(new))
            result = trainer.run(preset.train.steps, f"train {scene.name}", ctx.progress, scene.val,
                                 preset.train.val_every)
        self.model.eval()
        self.scenes.append(scene.name)
        reused = [name for name, i in zip(self.model.layers, path) if self.model.owners[name][i] < index]
        router_log = self._add_to_routers(scene, seed)
        log = {"scene": scene.name, "genotype": genotype.to_dict(), "path": path, "reused_layers": reused,
               "search": search_log, "growth": growth_log, "val": result.get("val"), "router": router_log}
        self.logs.append(log)
        return log

    def _add_to_routers(self, scene: Scene, seed: int) -> dict:
        config = self.context.preset.router
        if not self.scene_routers:
            dim = self._paths().features().dim
            self.scene_routers = {"scene-router": SceneRouter(dim, config),
                                  "expert-gate": SceneRouter(dim, replace(config, lam=0.0))}
        train, held_out = scene_features(self._paths().features(), scene, self.context.device)
        return {name: router.to(self.context.device).add_scene(train, held_out, seed)
                for name, router in self.scene_routers.items()}

    def _paths(self) -> ScenePaths:
        return ScenePaths(self.model, self.scenes, self.scene_routers)

    def predict(self, left, right, scene=None):
        return self._paths()(left, right, scene)

    def routers(self):
        paths = self._paths()
        return {name: (lambda left, name=name: paths.route(left, name).scene) for name in self.scene_routers}

    def state(self):
        routers, router_tensors = router_state(self.scene_routers)
        return ({"type": "growing", **self.model.structure(), "scenes": self.scenes, "routers": routers},
                {**self.model.state_dict(), **router_tensors})

    def load_state(self, description, tensors):
        self.model = GrowingNet.from_structure(description).to(self.context.device)
        self.model.load_state_dict({k: v for k, v in tensors.items() if not k.startswith("router.")})
        self.model.freeze_all()
        self.model.eval()
        self.scenes = list(description["scenes"])
        self.scene_routers = {name: r.to(self.context.device)
                              for name, r in load_routers(description.get("routers", {}), tensors).items()}

    def parameter_counts(self):
        per_scene, reused = [], []
        for i, path in enumerate(self.model.paths):
            total, old = self.model.path_parameters(path, i)
            per_scene.append(total)
            reused.append(old)
        return {"total": count_parameters(self.model), "per_scene": per_scene, "reused": reused}
