"""Saving and loading whole models through checkpoints, by a registered model type."""

from __future__ import annotations

import os

import torch

from ragstereo.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from ragstereo.nn.genotype import Genotype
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


LOADERS = {"stereonet": load_stereonet}


def load_model(directory: str | os.PathLike, device: torch.device | str = "cpu"):
    """Rebuild the model a checkpoint describes, in eval mode on ``device``; returns (model, manifest)."""
    manifest, tensors = load_checkpoint(directory)
    kind = manifest.get("model", {}).get("type")
    if kind not in LOADERS:
        raise CheckpointError(f"{directory}: unknown model type {kind!r}; known: {sorted(LOADERS)}")
    model = LOADERS[kind](manifest, tensors)
    return model.to(device).eval(), manifest
