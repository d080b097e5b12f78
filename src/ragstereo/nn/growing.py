"""The growing model of RAG: per layer a bank of units, per scene a path through the banks.

A scene's architecture is one unit index per layer (in :func:`layer_names` order). Units record
the scene that created them (``owners``); once a later scene starts, the units of earlier scenes
never change again: they are frozen (``requires_grad`` off), run in eval mode inside any path,
and stay out of every optimizer.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import torch
import torch.nn as nn

from ragstereo.nn.genotype import Genotype
from ragstereo.nn.network import NetConfig, build_unit, count_parameters, feature_layers, forward_units, layer_names


class GrowingNet(nn.Module):
    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        self.layers = layer_names(config)
        self.banks = nn.ModuleDict({name: nn.ModuleList() for name in self.layers})
        self.owners: dict[str, list[int]] = {name: [] for name in self.layers}
        self.genotypes: dict[str, list[int]] = {name: [] for name in self.layers}  # genotype index per unit
        self.scene_genotypes: list[Genotype] = []
        self.paths: list[list[int]] = []

    # -- building ---------------------------------------------------------------------------------

    def new_units(self, genotype: Genotype) -> dict[str, nn.Module]:
        """A fresh unit per layer built from ``genotype`` (not yet added to the banks)."""
        return {name: build_unit(self.config, name, genotype) for name in self.layers}

    def add_unit(self, layer: str, unit: nn.Module, owner: int, genotype_index: int) -> int:
        self.banks[layer].append(unit)
        self.owners[layer].append(owner)
        self.genotypes[layer].append(genotype_index)
        return len(self.banks[layer]) - 1

    def remove_unit(self, layer: str, index: int) -> None:
        """Delete a unit no path uses; indices above it shift down by one."""
        if any(path[self.layers.index(layer)] == index for path in self.paths):
            raise ValueError(f"unit {index} of {layer} is on a stored path")
        bank = self.banks[layer]
        self.banks[layer] = nn.ModuleList([u for i, u in enumerate(bank) if i != index])
        del self.owners[layer][index]
        del self.genotypes[layer][index]
        for path in self.paths:
            k = self.layers.index(layer)
            if path[k] > index:
                path[k] -= 1

    def freeze_all(self) -> None:
        """Freeze every unit now in the banks (called before a new scene's units are added)."""
        for p in self.parameters():
            p.requires_grad_(False)

    def begin_scene(self, genotype: Genotype) -> None:
        """Start the next scene: every unit now in the banks frozen, ``genotype`` the one its new units
        are built from (:meth:`add_new_unit`)."""
        self.freeze_all()
        self.scene_genotypes.append(genotype)

    def add_new_unit(self, layer: str, unit: nn.Module) -> int:
        """Add a unit of the scene begun last (its owner and genotype); returns its index in the bank."""
        if not self.scene_genotypes:
            raise RuntimeError("begin_scene() before adding its units")
        scene = len(self.scene_genotypes) - 1
        return self.add_unit(layer, unit, scene, scene)

    def commit_path(self, path: Sequence[int]) -> None:
        """Store the path of the scene begun last: one index per layer, each of a unit in its bank."""
        if len(self.paths) != len(self.scene_genotypes) - 1:
            raise RuntimeError(f"{len(self.paths)} paths stored for {len(self.scene_genotypes)} begun scenes")
        if len(path) != len(self.layers):
            raise ValueError(f"a path has one unit index per layer ({len(self.layers)}), got {len(path)}")
        bad = [name for name, i in zip(self.layers, path) if not 0 <= i < len(self.banks[name])]
        if bad:
            raise ValueError(f"the path names no unit of {bad[0]}: {list(path)}")
        self.paths.append(list(path))

    def owned_units(self, path: Sequence[int], scene: int) -> list[nn.Module]:
        """The units of ``path`` that scene ``scene`` created (its new units, the ones it trains)."""
        return [self.banks[name][i] for name, i in zip(self.layers, path) if self.owners[name][i] == scene]

    # -- running ----------------------------------------------------------------------------------

    def units_of(self, path: Sequence[int]) -> dict[str, nn.Module]:
        if len(path) != len(self.layers):
            raise ValueError(f"a path has one unit index per layer ({len(self.layers)}), got {len(path)}")
        return {name: self.banks[name][i] for name, i in zip(self.layers, path)}

    def forward_path(self, path: Sequence[int], left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return forward_units(self.units_of(path), self.config, left, right)

    def forward_scene(self, scene: int, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.forward_path(self.paths[scene], left, right)

    def scene_units(self, scene: int) -> dict[str, nn.Module]:
        return self.units_of(self.paths[scene])

    def router_units(self) -> dict[str, nn.Module]:
        """The first scene's Feature Net units: frozen from the second scene on, so the router's
        image representation never drifts."""
        units = self.units_of(self.paths[0])
        return {n: units[n] for n in feature_layers(self.config)}

    def train_only(self, units: Mapping[str, nn.Module] | Sequence[nn.Module]) -> None:
        """Everything in eval mode (frozen BatchNorm statistics) except ``units``."""
        self.eval()
        for unit in (units.values() if isinstance(units, Mapping) else units):
            unit.train()

    # -- accounting -------------------------------------------------------------------------------

    def path_parameters(self, path: Sequence[int], scene: int) -> tuple[int, int]:
        """(parameters of the path, of which from units created before ``scene``)."""
        total = reused = 0
        for name, i in zip(self.layers, path):
            n = count_parameters(self.banks[name][i])
            total += n
            if self.owners[name][i] < scene:
                reused += n
        return total, reused

    def structure(self) -> dict:
        """Plain data that rebuilds the banks (with :meth:`from_structure`) before loading weights."""
        return {"config": self.config.to_dict(), "genotypes": [g.to_dict() for g in self.scene_genotypes],
                "owners": self.owners, "unit_genotypes": self.genotypes, "paths": self.paths}

    @classmethod
    def from_structure(cls, data: dict) -> "GrowingNet":
        net = cls(NetConfig.from_dict(data["config"]))
        net.scene_genotypes = [Genotype.from_dict(g) for g in data["genotypes"]]
        for name in net.layers:
            for owner, g in zip(data["owners"][name], data["unit_genotypes"][name]):
                net.add_unit(name, build_unit(net.config, name, net.scene_genotypes[g]), owner, g)
        net.paths = [list(p) for p in data["paths"]]
        return net
