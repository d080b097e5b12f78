"""Evaluation of a strategy after a scene: every scene seen so far, with the true scene's path
(the oracle) and with each of the strategy's routers.

A frame a router sends to its own scene gets the oracle's prediction (the same path); only a
misrouted frame runs a second path. The routers' confusion counts test frames of scene j sent
to scene k.
"""

from __future__ import annotations

import torch
from tqdm import tqdm

from ragstereo import distributed
from ragstereo.continual.strategies.base import Strategy
from ragstereo.data.benchmarks import TaskStream
from ragstereo.data.dataset import load_record
from ragstereo.metrics import StereoMeter
from ragstereo.training import precision


def evaluate_seen(strategy: Strategy, stream: TaskStream, learned: int, progress: bool = True) -> dict:
    """After learning scene ``learned``: oracle and routed EPE/D1 on scenes 0..learned.

    Returns ``{"epe": [...], "d1": [...], "routers": {name: {"epe", "d1", "confusion"}}}``.
    """
    device = strategy.context.device
    routers = strategy.routers()
    n = learned + 1
    result = {"epe": [], "d1": [], "routers": {name: {"epe": [], "d1": [], "confusion": [[0] * n for _ in range(n)]}
                                               for name in routers}}
    with torch.inference_mode(), precision(device, strategy.context.preset.train.bf16):
        for j in range(n):
            oracle = StereoMeter()
            routed = {name: StereoMeter() for name in routers}
            desc = f"after {stream[learned].name}: test {stream[j].name}"
            records = distributed.shard(stream[j].test)  # each rank its share; metrics gathered below
            for record in tqdm(records, desc=desc, unit="pair", disable=not progress or not distributed.is_main(),
                               leave=False):
                sample = load_record(record)
                left, right = sample["left"][None].to(device), sample["right"][None].to(device)
                target, valid = sample["disparity"][None], sample["valid"][None]
                preds = {j: strategy.predict(left, right, j).float().cpu()}
                oracle.update(preds[j], target, valid)
                for name, route in routers.items():
                    k = int(route(left)[0])
                    result["routers"][name]["confusion"][j][k] += 1
                    if k not in preds:
                        preds[k] = strategy.predict(left, right, k).float().cpu()
                    routed[name].update(preds[k], target, valid)
            for res, meter in [(result, oracle)] + [(result["routers"][m], routed[m]) for m in routers]:
                value = meter.gathered().result()
                res["epe"].append(value["epe"])
                res["d1"].append(value["d1"])
    for res in result["routers"].values():
        res["confusion"] = [[sum(col) for col in zip(*distributed.gather_lists([row]))] for row in res["confusion"]]
    return result


def routing_summary(confusion: list[list[int]]) -> dict:
    """Accuracy over all frames, per scene (recall of each row) and the confusion matrix itself."""
    per_scene = [row[j] / sum(row) if sum(row) else float("nan") for j, row in enumerate(confusion)]
    total = sum(map(sum, confusion))
    correct = sum(confusion[j][j] for j in range(len(confusion)))
    return {"accuracy": correct / total if total else float("nan"), "per_scene": per_scene, "confusion": confusion}
