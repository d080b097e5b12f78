"""Saving and loading whole models through checkpoints, by a registered model type."""

from __future__ import annotations

import os

import torch

from ragstereo.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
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


def load_stereonet(manifest: dict, tensors: dict[str, torch.Tensor]) -> StereoNet:
    spec = manifest["model"]
    net = StereoNet(NetConfig.from_dict(spec["config"]), Genotype.from_dict(spec["genotype"]))
    missing, unexpected = net.load_state_dict(model_tensors(tensors), strict=False)
    if missing or unexpected:
        raise CheckpointError(f"weights do not match the manifest's model (missing {missing[:3]}, "
                              f"unexpected {unexpected[:3]})")
    return net


class ScenePaths(torch.nn.Module):
    """A continual model as a predictor: one path per learned scene, chosen per frame by a router.

    ``net`` is a :class:`GrowingNet` (RAG) or an :class:`ExpertBank` (Expert Gate): anything with
    ``forward_scene``, ``router_units`` and ``config``. ``routers`` maps a name to a
    :class:`SceneRouter` over the features of the first scene's frozen Feature Net; the first is
    the one used. Without a router, or after
    :meth:`select`, the chosen scene's path runs (default: the last scene's).
    """

    def __init__(self, net: GrowingNet, scenes: list[str], routers: dict[str, SceneRouter] | None = None):
        super().__init__()
        self.net, self.scenes = net, list(scenes)
        self.routers = torch.nn.ModuleDict(routers or {})
        self.scene: int | None = None if self.routers else len(scenes) - 1
        self.last_route: Route | None = None

    def select(self, name: str | None) -> None:
        """Force the path of scene ``name``; ``None`` goes back to routing."""
        if name is None:
            self.scene = None if self.routers else len(self.scenes) - 1
            return
        if name not in self.scenes:
            raise ValueError(f"the model knows the scenes {self.scenes}, not {name!r}")
        self.scene = self.scenes.index(name)

    def use_router(self, name: str) -> None:
        """Route with the router ``name`` (RAG models carry ``scene-router`` and ``expert-gate``)."""
        if name not in self.routers:
            raise ValueError(f"the model has the routers {list(self.routers)}, not {name!r}")
        order = [name] + [n for n in self.routers if n != name]
        self.routers = torch.nn.ModuleDict({n: self.routers[n] for n in order})

    def features(self) -> SceneFeatures:
        scale = next(iter(self.routers.values())).config.scale if self.routers else 0.5
        return SceneFeatures(self.net.router_units(), self.net.config, scale)

    def route(self, left: torch.Tensor, router: str | None = None) -> Route:
        if not self.routers:
            raise RuntimeError("this model has no scene router")
        name = router or next(iter(self.routers))
        return self.routers[name].route(self.features()(left))

    def forward(self, left: torch.Tensor, right: torch.Tensor, scene: int | None = None) -> torch.Tensor:
        if scene is None and self.scene is None:
            self.last_route = self.route(left)
            return run_per_scene(self.net.forward_scene, self.last_route.scene, left, right)
        return self.net.forward_scene(self.scene if scene is None else scene, left, right)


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


def load_mixture(manifest: dict, tensors: dict[str, torch.Tensor]) -> MixtureOfExperts:
    model = MixtureOfExperts.from_structure(manifest["model"])
    model.load_state_dict(tensors)
    return model


LOADERS = {"stereonet": load_stereonet, "growing": load_growing, "experts": load_experts, "moe": load_mixture}


def load_model(directory: str | os.PathLike, device: torch.device | str = "cpu"):
    """Rebuild the model a checkpoint describes, in eval mode on ``device``; returns (model, manifest)."""
    manifest, tensors = load_checkpoint(directory)
    kind = manifest.get("model", {}).get("type")
    if kind not in LOADERS:
        raise CheckpointError(f"{directory}: unknown model type {kind!r}; known: {sorted(LOADERS)}")
    model = LOADERS[kind](manifest, tensors)
    return model.to(device).eval(), manifest


def model_scenes(manifest: dict) -> list[str]:
    """The scenes a checkpoint's model has learned, in order."""
    return list(manifest.get("model", {}).get("scenes") or manifest.get("scenes") or [])
