"""The growing model of RAG: per layer a bank of units, per scene a path through the banks.

A scene's architecture is one unit index per layer (in :func:`layer_names` order). Units record
the scene that created them (``owners``); once a later scene starts, the units of earlier scenes
never change again: they are frozen (``requires_grad`` off), run in eval mode inside any path,
and stay out of every optimizer.

An *adapter* reuses an earlier scene's unit with BatchNorm of the new scene's own (task-specific
normalisation): a copy of the unit whose convolutions stay frozen at the earlier unit's values and
whose BatchNorm affine and statistics the new scene trains. The earlier unit itself is untouched, so
every earlier path stays bit-identical. ``adapts`` records, per unit, the index of the unit it adapts
(-1: none). In the parameter counts an adapter's frozen copy counts once, as its base's (reused), and
only its BatchNorm as the scene's own.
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
        self.adapts: dict[str, list[int]] = {name: [] for name in self.layers}  # the unit each adapts, -1: none
        self.scene_genotypes: list[Genotype] = []
        self.paths: list[list[int]] = []

    # -- building ---------------------------------------------------------------------------------

    def new_units(self, genotype: Genotype) -> dict[str, nn.Module]:
        """A fresh unit per layer built from ``genotype`` (not yet added to the banks)."""
        return {name: build_unit(self.config, name, genotype) for name in self.layers}

    def add_unit(self, layer: str, unit: nn.Module, owner: int, genotype_index: int, adapts: int = -1) -> int:
        self.banks[layer].append(unit)
        self.owners[layer].append(owner)
        self.genotypes[layer].append(genotype_index)
        self.adapts[layer].append(adapts)
        return len(self.banks[layer]) - 1

    def remove_unit(self, layer: str, index: int) -> None:
        """Delete a unit no path uses; indices above it shift down by one."""
        if any(path[self.layers.index(layer)] == index for path in self.paths):
            raise ValueError(f"unit {index} of {layer} is on a stored path")
        if index in self.adapts[layer]:
            raise ValueError(f"unit {index} of {layer} has an adapter")
        bank = self.banks[layer]
        self.banks[layer] = nn.ModuleList([u for i, u in enumerate(bank) if i != index])
        del self.owners[layer][index]
        del self.genotypes[layer][index]
        del self.adapts[layer][index]
        self.adapts[layer] = [a - 1 if a > index else a for a in self.adapts[layer]]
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

    def add_adapter(self, layer: str, base: int) -> int:
        """Add, for the scene begun last, an adapter of unit ``base`` of ``layer`` (an earlier scene's):
        a copy whose BatchNorm alone trains; returns its index in the bank."""
        import copy

        if not self.scene_genotypes:
            raise RuntimeError("begin_scene() before adding its units")
        scene = len(self.scene_genotypes) - 1
        if not 0 <= base < len(self.banks[layer]) or self.owners[layer][base] >= scene:
            raise ValueError(f"an adapter adapts a unit of an earlier scene; unit {base} of {layer} is not one")
        unit = copy.deepcopy(self.banks[layer][base])
        for module in unit.modules():
            trains = isinstance(module, nn.modules.batchnorm._BatchNorm)
            for param in module.parameters(recurse=False):
                param.requires_grad_(trains)
        return self.add_unit(layer, unit, scene, self.genotypes[layer][base], adapts=base)

    def own_parameters(self, layer: str, index: int) -> int:
        """The parameters unit ``index`` of ``layer`` holds of its own: all of them, or an adapter's
        BatchNorm only."""
        unit = self.banks[layer][index]
        if self.adapts[layer][index] < 0:
            return count_parameters(unit)
        return sum(p.numel() for m in unit.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)
                   for p in m.parameters(recurse=False))

    def reuses(self, layer: str, index: int, scene: int) -> bool:
        """Whether unit ``index`` of ``layer`` on scene ``scene``'s path is reused: an earlier scene's
        unit, or an adapter of one."""
        return self.owners[layer][index] < scene or self.adapts[layer][index] >= 0

    def unique_parameters(self) -> int:
        """The parameters of every unit, an adapter's frozen copy counted once (as its base)."""
        return sum(self.own_parameters(name, i) for name in self.layers for i in range(len(self.banks[name])))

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
        """(parameters of the path, of which from units created before ``scene``: an adapter's frozen
        copy counts as reused, its BatchNorm as the scene's)."""
        total = reused = 0
        for name, i in zip(self.layers, path):
            n = count_parameters(self.banks[name][i])
            total += n
            if self.owners[name][i] < scene:
                reused += n
            elif self.adapts[name][i] >= 0:
                reused += n - self.own_parameters(name, i)
        return total, reused

    def structure(self) -> dict:
        """Plain data that rebuilds the banks (with :meth:`from_structure`) before loading weights."""
        data = {"config": self.config.to_dict(), "genotypes": [g.to_dict() for g in self.scene_genotypes],
                "owners": self.owners, "unit_genotypes": self.genotypes, "paths": self.paths}
        if any(a >= 0 for adapts in self.adapts.values() for a in adapts):  # models without adapters: as before
            data["adapts"] = self.adapts
        return data

    @classmethod
    def from_structure(cls, data: dict) -> "GrowingNet":
        net = cls(NetConfig.from_dict(data["config"]))
        net.scene_genotypes = [Genotype.from_dict(g) for g in data["genotypes"]]
        adapts = data.get("adapts", {})
        for name in net.layers:
            bases = adapts.get(name, [-1] * len(data["owners"][name]))
            for owner, g, base in zip(data["owners"][name], data["unit_genotypes"][name], bases):
                net.add_unit(name, build_unit(net.config, name, net.scene_genotypes[g]), owner, g, base)
        net.paths = [list(p) for p in data["paths"]]
        return net
