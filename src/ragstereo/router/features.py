"""The image representation the Scene Router reads: stable for the whole stream.

An autoencoder trained on one scene must see the same features for the same image when later
scenes arrive, so the representation only uses frozen parts: the first scene's Feature Net path
(frozen once the second scene starts, and the router of the first scene is trained after its
units finished training) and fixed colour statistics. Nothing is pretrained elsewhere.

Per image: the mean and standard deviation over space of every Feature Net channel, plus, for
three horizontal bands (sky, middle, road), the mean and standard deviation of each colour
channel and the mean luma gradient magnitude (fog and rain lower the contrast and add noise).
"""

from __future__ import annotations

from typing import Mapping

import torch
import torch.nn as nn
import torch.nn.functional as F

from ragstereo.data.transforms import COLOUR_FEATURES, colour_statistics
from ragstereo.nn.network import NetConfig, forward_features, pad_to_stride

class SceneFeatures(nn.Module):
    """Frozen Feature Net units -> pooled per-image features, concatenated with colour statistics.

    ``scale`` resizes the (left) image before the Feature Net runs: the router needs the look
    of the scene, not detail, and a half-size image costs a quarter of the full one.
    """

    def __init__(self, units: Mapping[str, nn.Module], config: NetConfig, scale: float = 0.5):
        super().__init__()
        self.units = dict(units)  # borrowed from the model: not registered, not saved twice
        self.config, self.scale = config, scale

    @property
    def dim(self) -> int:
        from ragstereo.nn.genotype import STEPS

        return 2 * STEPS * self.config.feature_width + COLOUR_FEATURES

    @torch.no_grad()
    def forward(self, images: torch.Tensor) -> torch.Tensor:
        for unit in self.units.values():
            unit.eval()
        if self.scale != 1.0:
            size = (max(12, round(images.shape[2] * self.scale)), max(12, round(images.shape[3] * self.scale)))
            images = F.interpolate(images, size=size, mode="bilinear", align_corners=False, antialias=True)
        h, w = images.shape[2:]
        feats = forward_features(self.units, self.config, pad_to_stride(images, self.config.stride))
        feats = feats[:, :, : -(-h // 3), : -(-w // 3)]  # drop the padding's own features
        flat = feats.flatten(2)
        return torch.cat([flat.mean(2), flat.std(2, unbiased=False), colour_statistics(images)], 1)


def record_features(features: SceneFeatures, records, device: torch.device) -> torch.Tensor:
    """(N, dim) router features of the left images of ``records`` (full size, one at a time)."""
    from ragstereo.data.dataset import load_record

    rows = [features(load_record(r, with_labels=False)["left"][None].to(device)) for r in records]
    return torch.cat(rows, 0)


def scene_features(features: SceneFeatures, scene, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Router features of a scene's training and held-out (val) pairs."""
    with torch.inference_mode():
        train = record_features(features, scene.train, device)
        held_out = record_features(features, scene.val, device)
    return train.clone(), held_out.clone()  # ordinary tensors, usable in autograd
