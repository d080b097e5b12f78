"""iCaRL adapted to dense disparity regression: rehearsal of herded exemplars plus distillation.

iCaRL is a class-incremental classifier: it keeps exemplars of each class chosen by herding,
replays them with the new classes, and distils the old network's sigmoid outputs. For stereo a
scene plays the role of a class: after each scene, ``memory`` (10 %) of its training pairs are
kept, chosen by herding on the L2-normalised, spatially pooled Feature Net output of the left
image; the next scenes train on their own pairs plus every exemplar (with its ground truth),
and the classification distillation becomes a smooth-L1 between the current and the frozen
previous network's disparities on every training crop (new pairs and exemplars), weight
``distill_weight``. There is no nearest-mean-of-exemplars classifier: the network regresses
disparity directly. No published iCaRL for stereo exists; this adaptation is ours. In
self-supervised mode exemplars are replayed without their ground truth (photometric loss).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ragstereo.continual.strategies.distillation import distillation_loss, frozen_teacher
from ragstereo.continual.strategies.finetune import LossTerm, SingleNetwork
from ragstereo.data.benchmarks import Scene
from ragstereo.data.dataset import load_record
from ragstereo.data.records import StereoRecord
from ragstereo.nn.network import forward_features, pad_to_stride


def herding(features: torch.Tensor, count: int) -> list[int]:
    """Indices of ``count`` rows chosen greedily so that their running mean stays closest to the
    mean of all (L2-normalised) rows; the order is the selection order."""
    f = F.normalize(features.double(), dim=1)
    mean = f.mean(0)
    chosen: list[int] = []
    total = torch.zeros_like(mean)
    for t in range(1, min(count, len(f)) + 1):
        dist = ((mean - (total + f) / t) ** 2).sum(1)
        if chosen:
            dist[chosen] = float("inf")
        i = int(dist.argmin())
        chosen.append(i)
        total += f[i]
    return chosen


@torch.no_grad()
def pooled_features(net, records, device: torch.device) -> torch.Tensor:
    """Spatial mean of ``net``'s Feature Net output on each record's left image: (N, C)."""
    net.eval()
    rows = []
    for record in records:
        left = load_record(record, with_labels=False)["left"][None].to(device)
        rows.append(forward_features(net.units, net.config, pad_to_stride(left, net.config.stride)).mean((2, 3)))
    return torch.cat(rows, 0).cpu()


def _record_to_dict(r: StereoRecord) -> dict:
    return {"left": str(r.left), "right": str(r.right), "disparity": None if r.disparity is None else str(r.disparity),
            "scene": r.scene, "disparity_format": r.disparity_format, "meta": r.meta,
            "depth": None if r.depth is None else str(r.depth)}


def _record_from_dict(d: dict) -> StereoRecord:
    from pathlib import Path

    return StereoRecord(Path(d["left"]), Path(d["right"]), None if d["disparity"] is None else Path(d["disparity"]),
                        d["scene"], d["disparity_format"], d.get("meta", {}),
                        None if d.get("depth") is None else Path(d["depth"]))


@dataclass(frozen=True)
class ICaRLSettings:
    """iCaRL's settings, from the preset's ``baselines`` section (``memory``, ``distill_weight``)."""

    memory: float          # exemplars kept per scene, as a share of its training pairs
    distill_weight: float

    @classmethod
    def from_preset(cls, preset) -> "ICaRLSettings":
        return cls(preset.baselines.memory, preset.baselines.distill_weight)


class ICaRL(SingleNetwork):
    name = "icarl"
    settings_type = ICaRLSettings

    def __init__(self, context):
        super().__init__(context)
        self.memory: list[StereoRecord] = []

    def scene_records(self, scene: Scene) -> list:
        return list(scene.train) + self.memory

    def loss_terms(self, scene: Scene, index: int) -> list[LossTerm]:
        # the teacher is the network before this scene; the first scene has nothing to remember
        weight = self.settings.distill_weight
        return [distillation_loss(frozen_teacher(self.net), weight)] if self.memory else []

    def after_scene(self, scene: Scene, index: int) -> dict:
        count = max(1, round(self.settings.memory * len(scene.train)))
        order = herding(pooled_features(self.net, scene.train, self.context.device), count)
        self.memory += [scene.train[i] for i in order]
        return {"exemplars": [str(scene.train[i].left) for i in order], "memory": len(self.memory)}

    def state(self):
        description, tensors = super().state()
        return {**description, "exemplars": [_record_to_dict(r) for r in self.memory]}, tensors

    def load_state(self, description, tensors):
        super().load_state(description, tensors)
        self.memory = [_record_from_dict(d) for d in description.get("exemplars", [])]
