"""The base guard: a derived genotype replaces the base genotype only on evidence.

The cell search ranks ops on a weight-sharing supernet; what a scene finally gets is its derived
cells trained on their own. Before RAG builds a scene's path from a derived genotype that is not
the base one, each candidate (derived and base, their new units initialised as RAG would) trains
``steps`` iterations on copies of its units, on the scene's training pairs with the scene's
training settings (the schedule shortened to ``steps``), and is validated on the held-out pairs; the one with the lower EPE is kept. The
copies are then dropped, so the kept units start training from the same weights as without the
guard. This is our addition, not the paper's (docs/design.md, "Cell search"): from a pretrained start the
base genotype inherits a whole network trained as one, which a short search rarely beats.

The reuse guard (``GrowthConfig.guard_steps``, also ours) runs the same trial on a grown path, its
reused units frozen as on the real path, against a path of new units only (a network of the scene's
own, as Expert Gate gives it), and keeps the grown path unless the new one validates better.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import Mapping, Sequence

import torch
import torch.nn as nn

from ragstereo.data.records import StereoRecord
from ragstereo.nn.genotype import Genotype
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.network import NetConfig, count_parameters
from ragstereo.train.trainer import JsonlLog, TrainConfig, Trainer, TrainTarget, evaluate


def trial(units: Mapping[str, nn.Module], genotype: Genotype, net_config: NetConfig,
          train: Sequence[StereoRecord], val: Sequence[StereoRecord], config: TrainConfig, steps: int,
          device: torch.device, seed: int, logger: JsonlLog | None = None, progress: bool = True,
          desc: str = "guard", frozen: Sequence[str] = ()) -> dict:
    """Train copies of ``units`` (one per layer, built from ``genotype``) as one network for ``steps``
    iterations; return its validation metrics and parameter count. ``units`` are not changed. The
    layers named in ``frozen`` keep their units as they are (no gradient, BatchNorm statistics frozen),
    as a grown path's reused units."""
    net = GrowingNet(net_config)
    net.begin_scene(genotype)
    path = [net.add_new_unit(name, copy.deepcopy(unit)) for name, unit in units.items()]
    net.commit_path(path)
    net = net.to(device)
    short = replace(config, steps=steps, warmup=min(config.warmup, steps // 4))  # a short run of the schedule

    def predict(left, right):
        return net.forward_path(path, left, right)

    own = [net.banks[name][i] for name, i in zip(net.layers, path) if name not in frozen]
    for name, i in zip(net.layers, path):
        if name in frozen:
            net.banks[name][i].requires_grad_(False)
    params = [p for unit in own for p in unit.parameters() if p.requires_grad]
    if not params:  # an all-reused path: nothing trains
        net.eval()
        result = evaluate(predict, val, device, progress=False, bf16=config.bf16, batch_size=config.eval_batch,
                          net=net_config)
        return {**result, "parameters": count_parameters(net)}
    target = TrainTarget(net, predict, params, lambda: net.train_only(own))
    trainer = Trainer(target, train, short, device=device, seed=seed, logger=logger)
    trainer.run(steps, desc, progress)
    return {**trainer.validate(val, desc), "parameters": count_parameters(net)}


def choose(candidates: Mapping[str, tuple[Genotype, Mapping[str, nn.Module]]], net_config: NetConfig,
           train: Sequence[StereoRecord], val: Sequence[StereoRecord], config: TrainConfig, steps: int,
           device: torch.device, seed: int, logger: JsonlLog | None = None, progress: bool = True,
           desc: str = "guard", frozen: Mapping[str, Sequence[str]] | None = None) -> tuple[str, dict]:
    """The name of the candidate with the lowest validation EPE after its trial (ties: the first
    named), and the log ``{"steps", "val": {name: metrics}, "kept"}``. Every candidate trains on the
    same batches (one seed); ``frozen`` names, per candidate, the layers whose units stay frozen."""
    if not val:
        raise ValueError("the guard needs held-out validation pairs")
    frozen = frozen or {}
    scores = {name: trial(units, genotype, net_config, train, val, config, steps, device, seed, logger, progress,
                          f"{desc} {name}", frozen.get(name, ())) for name, (genotype, units) in candidates.items()}
    kept = min(scores, key=lambda name: scores[name]["epe"])
    return kept, {"steps": steps, "val": scores, "kept": kept}
