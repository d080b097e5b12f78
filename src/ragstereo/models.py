"""Saving and loading whole models through checkpoints, by a registered model type."""

from __future__ import annotations

import os

import torch

from ragstereo.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from ragstereo.nn.genotype import Genotype
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.network import NetConfig, StereoNet


def save_stereonet(directory: str | os.PathLike, net: StereoNet, extra: dict | None = None) -> None:
    manifest = {"model": {"type": "stereonet", "config": net.config.to_dict(),
                          "genotype": net.genotype.to_dict()}, **(extra or {})}
    save_checkpoint(directory, net.state_dict(), manifest)


def load_stereonet(manifest: dict, tensors: dict[str, torch.Tensor]) -> StereoNet:
    spec = manifest["model"]
    net = StereoNet(NetConfig.from_dict(spec["config"]), Genotype.from_dict(spec["genotype"]))
    missing, unexpected = net.load_state_dict(tensors, strict=False)
    if missing or unexpected:
        raise CheckpointError(f"weights do not match the manifest's model (missing {missing[:3]}, "
                              f"unexpected {unexpected[:3]})")
    return net


class ScenePaths(torch.nn.Module):
    """A RAG model as a predictor: runs the path of ``scene`` (a name; default the last scene)."""

    def __init__(self, net: GrowingNet, scenes: list[str]):
        super().__init__()
        self.net, self.scenes = net, list(scenes)
        self.scene = len(scenes) - 1

    def select(self, name: str) -> None:
        if name not in self.scenes:
            raise ValueError(f"the model knows the scenes {self.scenes}, not {name!r}")
        self.scene = self.scenes.index(name)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.net.forward_scene(self.scene, left, right)


def load_growing(manifest: dict, tensors: dict[str, torch.Tensor]) -> ScenePaths:
    spec = manifest["model"]
    net = GrowingNet.from_structure(spec)
    net.load_state_dict(tensors)
    return ScenePaths(net, spec["scenes"])


LOADERS = {"stereonet": load_stereonet, "growing": load_growing}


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
