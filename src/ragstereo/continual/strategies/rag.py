"""RAG: task-specific cell search, reusable network growth, and training of the new units only.

For scene t: search its cells on the supernet (or take the base genotype when the search is off);
the new units of the derived genotype start from the searched supernet's path of it
(``search.inherit``), or, from a pretrained start where the scene keeps the base genotype, from
the pretrained base network whole (``search.inherit_base``): every unit's tensors come from one
network, never a mix of two; and optionally from the second scene on what they
share with the units of the most related earlier scene (``search.inherit_related``); a derived
genotype that is not the base one is kept only if it validates better after a short trial beside
the base genotype (``search.guard``, when ``guard_steps`` > 0); then, from the second scene on, grow
the network over the frozen units of earlier scenes, and finally train the new units of the scene's
path. Earlier scenes' paths only hold frozen units, so their outputs never change (backward transfer
exactly 0).

In self-supervised mode (paper section 4.4) the scene's training pairs carry no labels: the cell
search and the growth score on the proxy source's pairs with their colours transferred to the
scene (``c0`` and ``phi`` from ``preset.selfsup``), the new units are pre-trained on those
pairs, then adapted on the scene with the photometric + smoothness loss; validation uses the
transferred proxy's held-out pairs. What each mode reads comes from ``self.view``
(:class:`~ragstereo.continual.supervision.Supervision`); this module never asks which mode it is.

After a scene is learned, its autoencoder is added to two routers over the same frozen
features (see :mod:`ragstereo.router`): ``scene-router`` (with the scene contrastive loss, used
by :meth:`RAG.predict`) and ``expert-gate`` (the plain autoencoder, for the comparison).
"""

from __future__ import annotations

import copy
from dataclasses import replace

from ragstereo.continual.strategies.base import Strategy, StrategyContext
from ragstereo.data.benchmarks import Scene
from ragstereo.nn.cell import Cell, inherit_shared, inherit_weights
from ragstereo.nn.genotype import BASE_GENOTYPE
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.network import StereoNet, count_parameters
from ragstereo.search.cells import search_cells
from ragstereo.search.growth import grow
from ragstereo.search.guard import choose
from ragstereo.inference.model import ScenePaths, load_routers, model_tensors, router_state
from ragstereo.router.features import scene_features
from ragstereo.router.router import SceneRouter
from ragstereo.train.trainer import Trainer, TrainTarget


class RAG(Strategy):
    name = "rag"
    tasks = ("stereo", "depth", "detection")

    def __init__(self, context: StrategyContext):
        super().__init__(context)
        self.model = GrowingNet(context.preset.net).to(context.device)
        self.base_params = count_parameters(StereoNet(context.preset.net))
        self.scene_routers: dict[str, SceneRouter] = {}

    def learn(self, scene: Scene, index: int) -> dict:
        ctx, preset = self.context, self.context.preset
        search_train, search_val, proxy_log = self.view.labelled_view(scene)  # labels for search and growth
        growth_config = self.view.growth(preset.growth)
        supernet = None
        if preset.search.epochs > 0:
            genotype, search_log, supernet = search_cells(search_train, search_val, preset.net, preset.train,
                                                          preset.search, ctx.device, self.seed_of(index, "search"),
                                                          ctx.logger, ctx.progress, f"search {scene.name}",
                                                          start=ctx.init.search_start() if ctx.init else None)
        else:
            genotype, search_log = BASE_GENOTYPE, None
        features = scene_features(self._paths().features(), scene, ctx.device) if index > 0 else None
        related = self._most_related(features) if preset.search.inherit_related else None
        units, inherited = self._initial_units(genotype, supernet, related)
        guard_log = None
        if supernet is not None and preset.search.guard_steps > 0 and genotype != BASE_GENOTYPE and \
                preset.search.method != "forward":  # the forward search scores the base among its candidates
            candidates = {"base": (BASE_GENOTYPE, *self._initial_units(BASE_GENOTYPE, supernet, related)),
                          "derived": (genotype, units, inherited)}  # base first: a tie keeps it
            kept, guard_log = choose({name: c[:2] for name, c in candidates.items()}, preset.net, search_train,
                                     search_val, preset.train, preset.search.guard_steps, ctx.device,
                                     self.seed_of(index, "guard"), ctx.logger, ctx.progress, f"guard {scene.name}")
            genotype, units, inherited = candidates[kept]
        self.model.begin_scene(genotype)
        if index == 0 or growth_config.epochs == 0:  # nothing to reuse, or growth switched off
            path = [self.model.add_new_unit(name, unit.to(ctx.device)) for name, unit in units.items()]
            growth_log = None
        else:
            fresh = {name: copy.deepcopy(unit) for name, unit in units.items()} if growth_config.guard_steps else None
            path, growth_log = grow(self.model, genotype, index, search_train, search_val, preset.train,
                                    growth_config, self.base_params, ctx.device, self.seed_of(index, "growth"),
                                    ctx.logger, ctx.progress, f"growth {scene.name}", new_units=units)
            if fresh is not None and growth_log["reused_layers"]:
                path, growth_log["guard"] = self._reuse_guard(path, genotype, fresh, index, scene,
                                                              (search_train, search_val))
        self.model.commit_path(path)
        new = self.model.owned_units(path, index)
        result = {}
        if new:
            result = self._train_units(new, path, scene, index, (search_train, search_val))
        self.model.eval()
        self.scenes.append(scene.name)
        reused = [name for name, i in zip(self.model.layers, path) if self.model.reuses(name, i, index)]
        router_log = self._add_to_routers(scene, self.seed_of(index, "router"), features)
        log = {"scene": scene.name, "genotype": genotype.to_dict(), "path": path, "reused_layers": reused,
               "search": search_log, "guard": guard_log, "base_tensors": inherited, "growth": growth_log,
               "related": None if related is None else {"scene": self.scenes[related["scene"]],
                                                        "errors": related["errors"]},
               "val": result.get("val"), "router": router_log}
        if proxy_log:
            log["self_supervised"] = {**proxy_log, "pretrain_val": result.get("pretrain_val")}
        return log

    def _reuse_guard(self, path, genotype, fresh, index: int, scene: Scene, labelled) -> tuple[list[int], dict]:
        """The grown ``path`` (its reused units frozen) against new units only (``fresh``: the scene's new
        units as they were before growth), each trained ``guard_steps`` steps (:func:`search.guard.choose`);
        where the new path validates better, the scene's grown units go and ``fresh`` becomes its path."""
        ctx, preset = self.context, self.context.preset
        layers = self.model.layers
        grown = {name: self.model.banks[name][k] for name, k in zip(layers, path)}
        reused = [name for name, k in zip(layers, path) if self.model.owners[name][k] < index]  # not adapters
        kept, log = choose({"grown": (genotype, grown), "new": (genotype, fresh)}, preset.net, *labelled,
                           preset.train, preset.growth.guard_steps, ctx.device, self.seed_of(index, "reuse-guard"),
                           ctx.logger, ctx.progress, f"reuse guard {scene.name}", frozen={"grown": reused})
        if kept == "new":
            for name, k in zip(layers, path):
                if self.model.owners[name][k] == index:  # the scene's grown unit (new, or an adapter)
                    self.model.remove_unit(name, k)
            path = [self.model.add_new_unit(name, unit.to(ctx.device)) for name, unit in fresh.items()]
        return path, log

    def _most_related(self, features) -> dict | None:
        """The earlier scene whose plain autoencoder reconstructs this scene's router features best (the
        most related one by Expert Gate's relatedness, which falls as that error grows); None on the first."""
        if features is None:
            return None
        train, held_out = features
        errors = self.scene_routers["expert-gate"].errors(held_out if len(held_out) else train).mean(0)
        return {"scene": int(errors.argmin()), "errors": [round(float(e), 6) for e in errors]}

    def _initial_units(self, genotype, supernet, related: dict | None = None) -> tuple[dict, dict | None]:
        """New units of ``genotype`` with their starting weights, and per unit the number of tensors
        taken from the pretrained base (None where none were). With ``related`` (see :meth:`_most_related`)
        every tensor a unit shares with that scene's unit of its layer comes from there last
        (``search.related_units`` "shared"), or, with "whole", a unit whose module is that unit's (a stem, the
        head, a cell of the same genotype) is copied whole and any other keeps its start."""
        units, inherited = self._start_units(genotype, supernet)
        if related is not None:
            whole = self.context.preset.search.related_units == "whole"
            old = self.model.scene_units(related["scene"])
            for name, unit in units.items():
                if not whole:
                    inherit_shared(unit, old[name])
                elif not isinstance(unit, Cell) or unit.nodes == old[name].nodes:  # the same module
                    unit.load_state_dict(old[name].state_dict())
        return units, inherited

    def _start_units(self, genotype, supernet) -> tuple[dict, dict | None]:
        """New units from the searched supernet and the pretrained start (see :meth:`_initial_units`)."""
        ctx, preset = self.context, self.context.preset
        units = self.model.new_units(genotype)
        inherited = None
        if supernet is not None and preset.search.inherit:  # the supernet trained every path on this scene
            # one source per unit: the pretrained base whole where the scene keeps the base genotype, else the pool
            base = ctx.init.base if ctx.init is not None and preset.search.inherit_base and \
                genotype == BASE_GENOTYPE else None
            for name, unit in units.items():
                if name in (base or supernet).units:  # a detector's head too, where the pretraining was a detector's
                    inherit_weights(unit, (base or supernet).units[name])
            if base is not None:
                inherited = {name: len(unit.state_dict()) for name, unit in units.items()}
        elif ctx.init is not None:  # pretrained: the base network's units, or the pretrained supernet's ops
            source = ctx.init.base if genotype == BASE_GENOTYPE else ctx.init.supernet
            if source is not None:
                for name, unit in units.items():
                    if name in source.units:
                        inherit_weights(unit, source.units[name])
        return units, inherited

    def _train_units(self, new, path, scene: Scene, index: int, labelled) -> dict:
        """Train the scene's new units (old ones frozen) through the stages of the mode
        (:meth:`Supervision.unit_stages`: in self mode the transferred proxy first, then the scene)."""
        ctx, results = self.context, {}
        for stage in self.view.unit_stages(scene, labelled):
            target = TrainTarget(self.model, lambda l, r: self.model.forward_path(path, l, r),
                                 [p for unit in new for p in unit.parameters() if p.requires_grad],
                                 lambda: self.model.train_only(new))
            trainer = Trainer(target, stage.records, stage.config, device=ctx.device,
                              seed=self.seed_of(index, stage.key), logger=ctx.logger)
            results[stage.key] = trainer.run(stage.config.steps, stage.desc, ctx.progress, stage.val,
                                             ctx.preset.train.val_every)
        return {**results["train"], "pretrain_val": results["proxy"].get("val")} if "proxy" in results \
            else results["train"]

    def _add_to_routers(self, scene: Scene, seed: int, features=None) -> dict:
        """Add the scene to both routers; ``features`` (train, held-out), where computed already, are
        the same as computed here: the features' units are frozen from the second scene on."""
        config = self.context.preset.router
        if not self.scene_routers:
            dim = self._paths().features().dim
            self.scene_routers = {"scene-router": SceneRouter(dim, config),
                                  "expert-gate": SceneRouter(dim, replace(config, lam=0.0))}
        train, held_out = features or scene_features(self._paths().features(), scene, self.context.device)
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
        self.model.load_state_dict(model_tensors(tensors))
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
        return {"total": self.model.unique_parameters(), "per_scene": per_scene, "reused": reused}
