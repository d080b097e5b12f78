"""Evaluation of a strategy after a scene: every scene seen so far, with the true scene's path
(the oracle) and with each of the strategy's routers.

A frame a router sends to its own scene gets the oracle's prediction (the same path); only a
misrouted frame runs a second path. The routers' confusion counts test frames of scene j sent
to scene k.
"""

from __future__ import annotations

import torch
from tqdm import tqdm

from ragstereo.core import distributed
from ragstereo.continual.strategies.base import Strategy
from ragstereo.data.benchmarks import TaskStream
from ragstereo.tasks.metrics import StereoMeter
from ragstereo.tasks.task import STEREO, Task, task_of
from ragstereo.train.trainer import eval_batches, precision


def evaluate_seen(strategy: Strategy, stream: TaskStream, learned: int, progress: bool = True) -> dict:
    """After learning scene ``learned``: oracle and routed EPE/D1 on scenes 0..learned.

    Returns ``{"epe": [...], "d1": [...], "scores": [...], "routers": {name: {"epe", "d1", "confusion"}}}``
    (``scores``: every metric of the oracle per scene; for depth RMSE, REL, log10 and the deltas).
    """
    device = strategy.context.device
    routers = strategy.routers()
    n = learned + 1
    result = {"epe": [], "d1": [], "scores": [], "routers": {name: {"epe": [], "d1": [], "confusion": [[0] * n for _ in range(n)]}
                                               for name in routers}}
    train, net = strategy.context.preset.train, strategy.context.preset.net
    with torch.inference_mode(), precision(device, train.bf16):
        for j in range(n):
            oracle = task_of(net).meter(net)
            routed = {name: task_of(net).meter(net) for name in routers}
            desc = f"after {stream[learned].name}: test {stream[j].name}"
            records = distributed.shard(stream[j].test)  # each rank its share; metrics gathered below
            with tqdm(total=len(records), desc=desc, unit="pair", leave=False,
                      disable=not progress or not distributed.is_main()) as bar:
                for batch in eval_batches(records, train.eval_batch):
                    _evaluate_batch(strategy, routers, j, batch, device, oracle, routed, result["routers"], task_of(net))
                    bar.update(len(batch["left"]))
            for res, meter in [(result, oracle)] + [(result["routers"][m], routed[m]) for m in routers]:
                value = meter.gathered().result()
                res["epe"].append(value["epe"])
                res["d1"].append(value["d1"])
            result["scores"].append(oracle.gathered().result())
    for res in result["routers"].values():
        res["confusion"] = [[sum(col) for col in zip(*distributed.gather_lists([row]))] for row in res["confusion"]]
    return result


def _evaluate_batch(strategy: Strategy, routers: dict, scene: int, batch: dict, device: torch.device,
                    oracle: StereoMeter, routed: dict[str, StereoMeter], counts: dict, task: Task = STEREO) -> None:
    """One batch of scene ``scene``'s test pairs: the oracle's prediction, then each router's, which
    runs another path only for the frames it sends elsewhere."""
    left, right = batch["left"].to(device), batch["right"].to(device)
    target, valid = task.ground_truth(batch)
    oracle_pred = strategy.predict(left, right, scene).float().cpu()
    oracle.update(oracle_pred, target, valid)
    for name, route in routers.items():
        chosen = route(left).cpu()
        pred = oracle_pred.clone()
        for k in chosen.unique().tolist():
            frames = (chosen == k).nonzero()[:, 0]
            counts[name]["confusion"][scene][k] += len(frames)
            if k != scene:
                pred[frames] = strategy.predict(left[frames.to(device)], right[frames.to(device)], k).float().cpu()
        routed[name].update(pred, target, valid)


def routing_summary(confusion: list[list[int]]) -> dict:
    """Accuracy over all frames, per scene (recall of each row) and the confusion matrix itself."""
    per_scene = [row[j] / sum(row) if sum(row) else float("nan") for j, row in enumerate(confusion)]
    total = sum(map(sum, confusion))
    correct = sum(confusion[j][j] for j in range(len(confusion)))
    return {"accuracy": correct / total if total else float("nan"), "per_scene": per_scene, "confusion": confusion}
