"""Training throughput with 1 and with N processes (torch.distributed, gloo on CPU, NCCL on GPUs).

    python benchmarks/bench_scale.py [--preset cpu] [--procs 2] [--steps 30] [--device cpu]

Each configuration trains the base network on the first scene of ``synthetic-weather`` for
``--steps`` iterations of the preset's global batch (split over the processes) after a few
warm-up steps, and reports pairs per second; on CPU the cores are shared out between the
processes (``OMP_NUM_THREADS`` = cores / processes). Prints both figures and their ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def worker(preset_name: str, steps: int, device_name: str, batch: int | None) -> None:
    from dataclasses import replace

    import torch

    from ragstereo.core import distributed
    from ragstereo.cli import load_stream, resolve_device
    from ragstereo.nn.network import StereoNet
    from ragstereo.continual.presets import get_preset
    from ragstereo.train.trainer import Trainer, TrainTarget

    device = resolve_device(device_name)
    preset = get_preset(preset_name)
    config = replace(preset.train, batch_size=batch or preset.train.batch_size)
    scene = load_stream("synthetic-weather", None, preset_name, 0)[0]
    torch.manual_seed(0)
    net = StereoNet(preset.net).to(device)
    trainer = Trainer(TrainTarget(net), scene.train, config, device=device, seed=0)
    trainer.run(3, progress=False)  # warm-up
    distributed.barrier()
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    trainer.run(steps, progress=False)
    if device.type == "cuda":
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    if distributed.is_main():
        print(json.dumps({"processes": distributed.world_size(), "pairs_per_s": steps * config.batch_size / seconds,
                          "seconds": seconds, "batch": config.batch_size, "threads": torch.get_num_threads()}))


def launch(procs: int, args) -> dict:
    cores = os.cpu_count() or 1
    env = dict(os.environ)
    if args.device == "cpu":
        env["OMP_NUM_THREADS"] = str(max(1, cores // procs))
    cmd = [sys.executable, __file__, "--worker", "--preset", args.preset, "--steps", str(args.steps),
           "--device", args.device] + (["--batch", str(args.batch)] if args.batch else [])
    if procs > 1:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(procs),
               *cmd[1:]]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads([line for line in out.splitlines() if line.startswith("{")][-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--procs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--batch", type=int, help="global batch (default: the preset's; must split over --procs)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.preset, args.steps, args.device, args.batch)
        return
    one = launch(1, args)
    many = launch(args.procs, args)
    print(f"{args.preset} on {args.device}, global batch {one['batch']}: 1 process {one['pairs_per_s']:.2f} pairs/s "
          f"({one['threads']} threads); {args.procs} processes {many['pairs_per_s']:.2f} pairs/s "
          f"({many['threads']} threads each) -> ratio {many['pairs_per_s'] / one['pairs_per_s']:.2f}")
    print(json.dumps({"one": one, "many": many, "ratio": many["pairs_per_s"] / one["pairs_per_s"]}))


if __name__ == "__main__":
    main()
