"""A bank of whole networks, one per scene (the experts of Expert Gate and of the mixture)."""

from __future__ import annotations

import torch
import torch.nn as nn

from ragstereo.nn.genotype import BASE_GENOTYPE, Genotype
from ragstereo.nn.network import NetConfig, StereoNet, feature_layers


class ExpertBank(nn.Module):
    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        self.experts = nn.ModuleList()

    def add(self, net: StereoNet) -> int:
        self.experts.append(net)
        return len(self.experts) - 1

    def forward_scene(self, scene: int, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.experts[scene](left, right)

    def scene_units(self, scene: int) -> dict[str, nn.Module]:
        return dict(self.experts[scene].units)

    def router_units(self) -> dict[str, nn.Module]:
        """The first expert's Feature Net: the stable image representation of the gates."""
        return {n: self.experts[0].units[n] for n in feature_layers(self.config)}

    def structure(self) -> dict:
        return {"config": self.config.to_dict(), "genotypes": [e.genotype.to_dict() for e in self.experts]}

    @classmethod
    def from_structure(cls, data: dict) -> "ExpertBank":
        bank = cls(NetConfig.from_dict(data["config"]))
        for g in data["genotypes"]:
            bank.add(StereoNet(bank.config, Genotype.from_dict(g) if g else BASE_GENOTYPE))
        return bank
