"""Per-scene cell search by forward-only scoring of the weight pool (``search.method = "forward"``).

The pool (the pretrained supernet, whose paths are genotypes) is first fine-tuned on the scene for
the search's training budget (``epochs x steps_per_epoch`` steps), one uniformly drawn genotype
per step under the skip cap. Then ``candidates`` genotypes, the base genotype always the first,
the rest drawn uniformly under the same cap, are each scored without training: the pool runs the
genotype's path, its BatchNorm statistics are rebuilt from the same full-size, un-augmented
training pairs for every candidate (``calibration_pairs``), and it is evaluated by EPE on the first
half of the held-out pairs. The ``rescore`` best are scored again on the second half, and the best
there is chosen: the first ranking's winner is biased low by the ranking itself (the winner's
curse), the second half is not. With the base among the candidates no guard is needed: a searched
genotype replaces the base only where it scores better.
"""

from __future__ import annotations

import random
from typing import Sequence

import torch

from ragstereo.data.records import StereoRecord
from ragstereo.nn.genotype import BASE_GENOTYPE, Genotype, random_genotype
from ragstereo.nn.network import NetConfig, StereoNet, load_from
from ragstereo.core.seeds import derive_seed
from ragstereo.train.trainer import (JsonlLog, TrainConfig, Trainer, TrainTarget, eval_batches, evaluate,
                                recalibrate_batchnorm)


def candidate_genotypes(count: int, rng: random.Random, max_skip: int | None) -> list[Genotype]:
    """The base genotype, then ``count - 1`` distinct random ones (at most ``max_skip`` skips per cell)."""
    out = [BASE_GENOTYPE]
    for _ in range(100 * count):
        if len(out) >= count:
            break
        genotype = random_genotype(rng, max_skip)
        if genotype not in out:
            out.append(genotype)
    return out


def score_path(supernet: StereoNet, genotype: Genotype, calibration: Sequence[dict], records: Sequence[StereoRecord],
               device: torch.device, batch_size: int) -> dict:
    """EPE and D1 of the pool's path of ``genotype`` on ``records`` after its BatchNorm statistics were
    rebuilt from the ``calibration`` batches (the same for every genotype)."""
    supernet.sample(genotype)
    supernet.eval()
    recalibrate_batchnorm(supernet.active_modules(), supernet, iter(calibration), len(calibration), device)
    return evaluate(supernet, records, device, progress=False, batch_size=batch_size, net=supernet.config)


def search_forward(train: Sequence[StereoRecord], val: Sequence[StereoRecord], net_config: NetConfig,
                   train_config: TrainConfig, config, device: torch.device, seed: int,
                   logger: JsonlLog | None = None, progress: bool = True, desc: str = "search",
                   start: StereoNet | None = None) -> tuple[Genotype, dict, StereoNet]:
    """The chosen genotype, the search log and the fine-tuned pool (sampled on the chosen path, its
    BatchNorm statistics rebuilt for it); ``config`` is a :class:`~ragstereo.search.cells.SearchConfig`."""
    if not val:
        raise ValueError("cell search needs held-out validation pairs")
    supernet = StereoNet(net_config, supernet=True)
    if start is not None:
        load_from(supernet, start)
    supernet = supernet.to(device)
    steps = config.epochs * config.steps_per_epoch
    paths_rng = random.Random(derive_seed(seed, "search", "paths"))
    if steps > 0:
        def paths():
            return [lambda: supernet.sample(random_genotype(paths_rng, config.max_skip))]

        trainer = Trainer(TrainTarget(supernet, paths=paths), train, config.phase_training(train_config),
                          device=device, seed=seed, logger=logger, total_steps=steps)
        trainer.run(steps, f"{desc} pool", progress)
    calibration = list(eval_batches(list(train)[: config.calibration_pairs], train_config.eval_batch))
    half = max(1, len(val) // 2)
    first, second = list(val)[:half], list(val)[half:] or list(val)[:half]
    candidates = candidate_genotypes(config.candidates, random.Random(derive_seed(seed, "search", "candidates")),
                                     config.max_skip)
    scored = []
    for k, genotype in enumerate(candidates):
        result = score_path(supernet, genotype, calibration, first, device, train_config.eval_batch)
        scored.append({"genotype": genotype.to_dict(), "base": k == 0, "epe": result["epe"], "d1": result["d1"]})
        if logger is not None:
            logger(event="search_candidate", phase=desc, index=k, epe=result["epe"], d1=result["d1"])
    ranked = sorted(range(len(candidates)), key=lambda k: (scored[k]["epe"], k))
    for k in ranked[: config.rescore]:
        result = score_path(supernet, candidates[k], calibration, second, device, train_config.eval_batch)
        scored[k].update(rescore_epe=result["epe"], rescore_d1=result["d1"])
    chosen = min(ranked[: config.rescore], key=lambda k: (scored[k]["rescore_epe"], k))
    genotype = candidates[chosen]
    supernet.sample(genotype)
    recalibrate_batchnorm(supernet.active_modules(), supernet, iter(calibration), len(calibration), device)
    supernet.eval()
    log = {"method": "forward", "config": config.to_dict(), "steps": steps, "candidates": scored,
           "first_split": len(first), "second_split": len(second), "chosen": chosen,
           "base_rank": ranked.index(0), "genotype": genotype.to_dict()}
    return genotype, log, supernet
