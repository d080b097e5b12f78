"""How much of a single network's error on each scene comes from BatchNorm's running statistics.

    python benchmarks/bench_bn_statistics.py RUN [--batches 8] [--crop 120x252] [--data-root DIR]

RUN is a run folder of a one-network method (finetune, ewc, icarl, joint). For each scene of its
benchmark it prints the EPE on training crops (batches of the run's size, with ground truth:
a diagnostic, not an evaluation) with the running statistics the network ended with, as every
evaluation uses them, and with each batch's own statistics (weights unchanged). A large gap
says the scene was forgotten in the normalisation more than in the weights.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
import yaml

from ragstereo.cli.common import size_type
from ragstereo.continual.strategies.distillation import frozen_teacher
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.tasks.metrics import epe
from ragstereo.inference.model import load_model
from ragstereo.nn.network import StereoNet
from ragstereo.train.trainer import TrainConfig, batch_stream


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--batches", type=int, default=8)
    parser.add_argument("--crop", type=size_type, default=None, help="HxW (default: the run's adaptation crop)")
    parser.add_argument("--data-root", default=None)
    args = parser.parse_args()
    config = yaml.safe_load((args.run / "config.yaml").read_text())
    net, _ = load_model(args.run / "model")
    if not isinstance(net, StereoNet):
        raise SystemExit(f"{args.run} holds a {type(net).__name__}, not one StereoNet")
    batch_stats = frozen_teacher(net)
    settings = config["settings"]  # the run's own, overrides included
    crop = tuple(args.crop or settings["selfsup"].get("adapt_crop") or settings["train"]["crop"])
    train = TrainConfig(**{**settings["train"], "crop": crop, "augment": False})
    scenes = load_benchmark(config["benchmark"], args.data_root, preset=config["preset"], seed=config["seed"])
    print(f"{args.run}: EPE (px) on {args.batches} x {train.batch_size} training crops of {crop[0]} x {crop[1]}")
    print(f"{'scene':10s} {'running statistics':>20s} {'batch statistics':>18s}")
    for scene in scenes:
        batches = batch_stream(scene.train, train, seed=0, with_labels=True)
        running, own = [], []
        with torch.no_grad():
            for _ in range(args.batches):
                batch = next(batches)
                pair, truth = (batch["left"], batch["right"]), (batch["disparity"], batch["valid"])
                running.append(epe(net(*pair), *truth))
                own.append(epe(batch_stats(*pair), *truth))
        print(f"{scene.name:10s} {sum(running) / len(running):20.3f} {sum(own) / len(own):18.3f}")


if __name__ == "__main__":
    main()
