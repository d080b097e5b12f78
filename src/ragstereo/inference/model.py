"""Saving and loading whole models through checkpoints, by a registered model type, and the one
interface (:class:`ContinualModel`) every loaded model has."""

from __future__ import annotations

import os

import torch

from ragstereo.core.files import checked_name
from ragstereo.core.checkpoint import CheckpointError, load_checkpoint, model_folder, save_checkpoint  # noqa: F401
from ragstereo.nn.genotype import Genotype
from ragstereo.nn.experts import ExpertBank
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.mixture import MixtureOfExperts
from ragstereo.nn.network import NetConfig, StereoNet
from ragstereo.router.features import SceneFeatures
from ragstereo.router.router import Route, SceneRouter


STATE_PREFIXES = ("router.", "strategy.")  # checkpoint tensors that are not the network's weights


def model_tensors(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The network's weights of a checkpoint: without routers (``router.``) and a strategy's own
    state (``strategy.``: EWC's Fisher, ...)."""
    return {k: v for k, v in tensors.items() if not k.startswith(STATE_PREFIXES)}


def save_stereonet(directory: str | os.PathLike, net: StereoNet, extra: dict | None = None) -> None:
    manifest = {"model": {"type": "stereonet", "config": net.config.to_dict(),
                          "genotype": net.genotype.to_dict()}, **(extra or {})}
    save_checkpoint(directory, net.state_dict(), manifest)


def load_stereonet(manifest: dict, tensors: dict[str, torch.Tensor]) -> OnePath:
    spec = manifest["model"]
    net = StereoNet(NetConfig.from_dict(spec["config"]), Genotype.from_dict(spec["genotype"]))
    missing, unexpected = net.load_state_dict(model_tensors(tensors), strict=False)
    if missing or unexpected:
        raise CheckpointError(f"weights do not match the manifest's model (missing {missing[:3]}, "
                              f"unexpected {unexpected[:3]})")
    return OnePath(net, model_scenes(manifest))


class ContinualModel(torch.nn.Module):
    """Every model a checkpoint holds, behind one interface: what ``predict``, ``stream`` and
    ``evaluate`` program against.

    - ``scenes``: the learned scenes in order; ``paths``: the names of the model's paths (its
      scenes when each scene has its own path, ``["model"]`` when one network answers all);
    - ``per_scene_paths``; ``config``: the network's :class:`NetConfig`;
    - ``routers`` (name -> :class:`SceneRouter`) and ``default_router``, the one used unless
      another is named (the first saved, or the one :meth:`use_router` chose);
    - ``selected``: the index of the path that runs while not routing, ``None`` while routing;
      :meth:`select` forces a scene's path and ``select(None)`` goes back to the default;
    - ``routed``: whether :meth:`forward` routes each frame; ``last_route``: the last routing.
    """

    per_scene_paths = False

    def __init__(self, scenes: list[str], routers: dict[str, SceneRouter] | None = None):
        super().__init__()
        self.scenes = list(scenes)
        self.routers = torch.nn.ModuleDict(routers or {})
        self.default_router: str | None = next(iter(self.routers), None)
        self.selected: int | None = self._default_path()
        self.last_route: Route | None = None

    @property
    def config(self) -> NetConfig:
        raise NotImplementedError

    @property
    def paths(self) -> list[str]:
        return ["model"]

    @property
    def routed(self) -> bool:
        return self.selected is None

    def _default_path(self) -> int | None:
        return None if self.routers else len(self.paths) - 1

    def forward_scene(self, scene: int, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def path_units(self, scene: int | None) -> dict[str, torch.nn.Module]:
        """The units (by layer) of the path that serves ``scene``: what online adaptation moves."""
        raise ValueError("this model is not built from cells by layer (the mixture of experts); it cannot "
                         "be adapted by blocks")

    def select(self, name: str | None) -> None:
        """Force the path of scene ``name``; ``None`` goes back to routing (or the default path)."""
        if name is None:
            self.selected = self._default_path()
            return
        if not self.per_scene_paths:
            raise ValueError("choosing a scene's path applies to continual models with one path per scene; "
                             "this model has one network for every scene")
        if name not in self.scenes:
            raise ValueError(f"the model knows the scenes {self.scenes}, not {name!r}")
        self.selected = self.scenes.index(name)

    def use_router(self, name: str) -> None:
        """Route with the router ``name`` from now on (RAG models carry ``scene-router`` and ``expert-gate``)."""
        if not self.routers:
            raise ValueError("choosing a router applies to continual models with routers; this model has none")
        if name not in self.routers:
            raise ValueError(f"the model has the routers {list(self.routers)}, not {name!r}")
        self.default_router = name

    def router(self, name: str | None = None) -> SceneRouter:
        if not self.routers:
            raise RuntimeError("this model has no scene router")
        return self.routers[name or self.default_router]

    def features(self) -> SceneFeatures:
        raise RuntimeError("this model has no scene router")

    def route(self, left: torch.Tensor, router: str | None = None) -> Route:
        chosen = self.router(router)
        return chosen.route(self.features()(left))

    def forward(self, left: torch.Tensor, right: torch.Tensor, scene: int | None = None) -> torch.Tensor:
        if scene is None and self.selected is None:
            self.last_route = self.route(left)
            return run_per_scene(self.forward_scene, self.last_route.scene, left, right)
        return self.forward_scene(self.selected if scene is None else scene, left, right)


class OnePath(ContinualModel):
    """One network for every scene (a single StereoNet, or the mixture of experts with its gate)."""

    def __init__(self, net: torch.nn.Module, scenes: list[str] | None = None):
        super().__init__(scenes or [])
        self.net = net

    @property
    def config(self) -> NetConfig:
        return self.net.config

    def forward_scene(self, scene, left, right):
        return self.net(left, right)

    def path_units(self, scene):
        if not isinstance(self.net, StereoNet):
            return super().path_units(scene)
        return dict(self.net.units)


class ScenePaths(ContinualModel):
    """A continual model with one path per learned scene, chosen per frame by a router.

    ``net`` is a :class:`GrowingNet` (RAG) or an :class:`ExpertBank` (Expert Gate): anything with
    ``forward_scene``, ``router_units`` and ``config``. ``routers`` run over the features of the
    first scene's frozen Feature Net. Without a router the last scene's path runs.
    """

    per_scene_paths = True

    def __init__(self, net: GrowingNet | ExpertBank, scenes: list[str], routers: dict[str, SceneRouter] | None = None):
        super().__init__(scenes, routers)
        self.net = net

    @property
    def config(self) -> NetConfig:
        return self.net.config

    @property
    def paths(self) -> list[str]:
        return self.scenes

    def features(self) -> SceneFeatures:
        """The routers' image features (before the first router exists: at the default scale 0.5)."""
        scale = self.router().config.scale if self.routers else 0.5
        return SceneFeatures(self.net.router_units(), self.net.config, scale)

    def forward_scene(self, scene, left, right):
        return self.net.forward_scene(scene, left, right)

    def path_units(self, scene):
        return self.net.scene_units(scene)


def run_per_scene(forward_scene, scenes: torch.Tensor, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """Run each frame of the batch through the path of its scene (one call per distinct scene)."""
    if bool((scenes == scenes[0]).all()):
        return forward_scene(int(scenes[0]), left, right)
    out = None
    for k in scenes.unique().tolist():
        idx = (scenes == k).nonzero()[:, 0]
        disp = forward_scene(k, left[idx], right[idx])
        out = disp.new_empty((len(scenes), *disp.shape[1:])) if out is None else out
        out[idx] = disp
    return out


def router_state(routers: dict[str, SceneRouter]) -> tuple[dict, dict[str, torch.Tensor]]:
    """Descriptions and tensors (keys ``router.<name>.<param>``) of named routers."""
    tensors = {f"router.{name}.{k}": v for name, r in routers.items() for k, v in r.state_dict().items()}
    return {name: r.description() for name, r in routers.items()}, tensors


def load_routers(descriptions: dict, tensors: dict[str, torch.Tensor]) -> dict[str, SceneRouter]:
    routers = {}
    for name, data in descriptions.items():
        router = SceneRouter.from_description(data)
        prefix = f"router.{name}."
        router.load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)})
        routers[name] = router
    return routers


def load_growing(manifest: dict, tensors: dict[str, torch.Tensor]) -> ScenePaths:
    spec = manifest["model"]
    net = GrowingNet.from_structure(spec)
    net.load_state_dict(model_tensors(tensors))
    return ScenePaths(net, spec["scenes"], load_routers(spec.get("routers", {}), tensors))


def load_experts(manifest: dict, tensors: dict[str, torch.Tensor]) -> ScenePaths:
    spec = manifest["model"]
    bank = ExpertBank.from_structure(spec)
    bank.load_state_dict(model_tensors(tensors))
    return ScenePaths(bank, spec["scenes"], load_routers(spec.get("routers", {}), tensors))


def load_mixture(manifest: dict, tensors: dict[str, torch.Tensor]) -> OnePath:
    model = MixtureOfExperts.from_structure(manifest["model"])
    model.load_state_dict(tensors)
    return OnePath(model, model_scenes(manifest))


LOADERS = {"stereonet": load_stereonet, "growing": load_growing, "experts": load_experts, "moe": load_mixture}


def load_model(directory: str | os.PathLike, device: torch.device | str = "cpu") -> tuple[ContinualModel, dict]:
    """Rebuild the model a checkpoint describes as a :class:`ContinualModel`, in eval mode on
    ``device``; returns (model, manifest)."""
    manifest, tensors = load_checkpoint(directory)
    spec = manifest.get("model")
    kind = spec.get("type") if isinstance(spec, dict) else None
    if kind not in LOADERS:
        raise CheckpointError(f"{directory}: unknown model type {kind!r}; known: {sorted(LOADERS)}")
    try:
        model = LOADERS[kind](manifest, tensors)
    except CheckpointError as exc:
        raise CheckpointError(f"{directory}: {exc}") from None
    except (RuntimeError, KeyError, TypeError, ValueError, IndexError) as exc:  # a manifest edited or cut short
        detail = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{directory}: the manifest's {kind} model does not match its weights or is "
                              f"malformed ({detail})") from None
    for name in dict.fromkeys([*model.scenes, *model.paths]):  # names from data become file names (export, stream)
        try:
            checked_name(name)
        except ValueError as exc:
            raise CheckpointError(f"{directory}: the manifest's {exc}") from None
    return model.to(device).eval(), manifest


def model_scenes(manifest: dict) -> list[str]:
    """The scenes a checkpoint's model has learned, in order."""
    return list(manifest.get("model", {}).get("scenes") or manifest.get("scenes") or [])
