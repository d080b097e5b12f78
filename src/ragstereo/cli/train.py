"""``ragstereo train``: one model on one scene."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path

from ragstereo.core.files import write_text
from ragstereo.cli.common import (CURRICULUM_NAMES, SOURCE_NAMES, command, device_option, number, pick_scene,
                                   preset_option, resolve_device, scene_options, size_type)
from ragstereo.core.locks import folder_lock
from ragstereo.core.seeds import seed_everything


def _train_options(p: argparse.ArgumentParser) -> None:
    scene_options(p)
    p.add_argument("--out", type=Path, required=True, help="run folder (model/, metrics.jsonl, config.yaml)")
    p.add_argument("--steps", type=number(int, at_least=1, at_most=10 ** 7), help="training iterations (default: the preset's)")
    device_option(p)
    p.add_argument("--overwrite", action="store_true", help="replace a model already in --out")
    p.add_argument("--init", help="pretrained (default: the base network shipped for the preset's network; "
                   "from scratch where none ships), scratch, or a ragstereo pretrain folder")


@command("train", "train one model on one scene of a benchmark")(_train_options)
def cmd_train(args: argparse.Namespace) -> int:
    from ragstereo.core.distributed import is_main

    if (args.out / "model" / "manifest.json").exists() and not args.overwrite:
        raise FileExistsError(f"{args.out / 'model'} holds a model already; pass --overwrite to replace it")
    with folder_lock(args.out, "train folder") if is_main() else contextlib.nullcontext():
        partial = [args.out / ".config.yaml.partial", args.out / ".metrics.jsonl.partial"]
        for path in partial:  # left by a killed run
            path.unlink(missing_ok=True)
        try:
            return _train(args, *partial)
        finally:  # on success they were renamed into place; on failure the old model's files stay as they were
            for path in partial:
                path.unlink(missing_ok=True)


def _train(args: argparse.Namespace, config_path: Path, metrics_path: Path) -> int:
    from dataclasses import replace

    import yaml

    from ragstereo.inference.sgbm import mean_disparity_baseline
    from ragstereo.core.distributed import is_main
    from ragstereo.inference.model import save_stereonet
    from ragstereo.inference.pretrained import resolve_initialisation
    from ragstereo.nn.network import StereoNet, count_parameters
    from ragstereo.continual.presets import get_preset
    from ragstereo.train.trainer import JsonlLog, TrainTarget, evaluate, fit

    seed_everything(args.seed)
    device = resolve_device(args.device, distributed=True)
    preset = get_preset(args.preset)
    config = replace(preset.train, steps=args.steps) if args.steps else preset.train
    scene = pick_scene(args)
    init = resolve_initialisation(args.init or "pretrained", preset.net)
    net = StereoNet(preset.net)
    net = (net if init is None else init.base_weights(net)).to(device)
    resolved = {"command": "train", "benchmark": args.benchmark, "scene": scene.name, "preset": args.preset,
                "seed": args.seed, "device": str(device), "net": preset.net.to_dict(), "train": config.to_dict(),
                "init": "scratch" if init is None else init.describe()}
    if is_main():
        write_text(config_path, yaml.safe_dump(resolved, sort_keys=False))
    print(f"training on {args.benchmark}/{scene.name}: {len(scene.train)} train, {len(scene.val)} val, "
          f"{len(scene.test)} test pairs; {count_parameters(net):,} parameters; {config.steps} steps on {device}")
    history = fit(TrainTarget(net), scene.train, scene.val, config, device=device, seed=args.seed,
                  logger=JsonlLog(metrics_path, scene=scene.name), desc=f"train {scene.name}")
    test = evaluate(net, scene.test, device, desc=f"test {scene.name}", module=net)
    baseline = mean_disparity_baseline(scene.train, scene.test)
    result = {"scene": scene.name, "test": test, "val": history["val"], "mean_disparity_baseline": baseline,
              "seconds": round(history["seconds"], 1), "parameters": count_parameters(net)}
    if is_main():
        save_stereonet(args.out / "model", net, {"scenes": [scene.name], "benchmark": args.benchmark,
                                                 "preset": args.preset, "test": test})
        write_text(args.out / "results.json", json.dumps(result, indent=2))
        os.replace(config_path, args.out / "config.yaml")
        if metrics_path.exists():
            os.replace(metrics_path, args.out / "metrics.jsonl")
    print(f"test {scene.name}: EPE {test['epe']:.3f} px, D1 {100 * test['d1']:.2f} % over {test['images']} pairs "
          f"(mean-disparity predictor: EPE {baseline['epe']:.3f} px, D1 {100 * baseline['d1']:.2f} %); "
          f"{history['seconds']:.0f} s of training; model in {args.out / 'model'}")
    return 0


def _pretrain_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="folder for base/model, supernet/model, metrics.jsonl, "
                   "pretrain.json and pretrain.png; an interrupted pretraining there continues")
    preset_option(p)
    p.add_argument("--steps", type=number(int, at_least=1, at_most=10 ** 7), help="steps for each network (default: 10 x the "
                   "preset's training steps per scene)")
    p.add_argument("--curriculum", choices=CURRICULUM_NAMES, help="pretrain in stages, each from the one before: "
                   "dots = synthetic-dots (base network), synthetic-dots-surfaces (base network), "
                   "synthetic-dots-surfaces again with seed + 1 (base network), then the weight pool on it from there; "
                   "photos (the shipped cpu base) = dots, then the weight pool on synthetic-photo-planes with seed + 2; "
                   "the stages before the last go to OUT/stages, --steps and --pairs hold for each (not with --source)")
    p.add_argument("--source", choices=SOURCE_NAMES,
                   help="what to pretrain on (default synthetic-flying): the flying boxes, the boxes with a floor "
                   "at a random height and slanted planes, random-dot pairs of random planes (only matching "
                   "explains them), or those planes with dots of their own, faint ones too, and a camera (a second "
                   "stage after synthetic-dots, with --init), or those planes painted with crops of photographs "
                   "(extra ragstereo[realdata])")
    p.add_argument("--pairs", type=number(int, at_least=2), help="training pairs of the source to render "
                   "(default: the preset's pairs per scene)")
    p.add_argument("--supernet-steps", type=number(int, at_least=1), help="steps for the weight pool (default: --steps)")
    p.add_argument("--no-supernet", action="store_true", help="pretrain the base network only (default: the weight pool, trained on its base path and a random "
                   "genotype's each step, whose base path is written as the base network)")
    p.add_argument("--retexture", type=number(float, at_least=0, at_most=1), default=0.0,
                   help="share (0-1) of the training pairs whose images are replaced by random dots over the same "
                   "geometry, so that only matching explains their disparities (default 0)")
    p.add_argument("--init", default="scratch", help="where the networks start: scratch (default), pretrained (the "
                   "weights shipped for the preset's network) or an earlier ragstereo pretrain folder (a "
                   "curriculum: e.g. synthetic-dots first, then synthetic-dots-surfaces); where that folder has no "
                   "weight pool, the pool starts from its base network (the base genotype's op on each edge)")
    p.add_argument("--task", choices=["stereo", "detection"], default="stereo", help="stereo (default), or "
                   "detection: the detector of run --task detection (the stereo network and its detection head) on "
                   "procedural object worlds that no run's benchmark renders (--pairs frames, default the preset's "
                   "three folds' worth), from --init's stereo weights (e.g. pretrained) and a fresh head; run --task "
                   "detection --init OUT then starts every method's detector from it, head included")
    p.add_argument("--crop", type=size_type, metavar="HxW", help="training crop (default: the preset's, 72x144 for cpu); "
                   "at most the source's frames (120x264 for cpu); recorded, and a pretraining is continued only with its own")
    p.add_argument("--seed", type=int, default=0)
    device_option(p)


@command("pretrain", "pretrain the weight pool (its base path is the base network) on a procedural source")(
    _pretrain_options)
def cmd_pretrain(args: argparse.Namespace) -> int:
    import sys
    from dataclasses import replace

    from ragstereo.inference.pretrained import resolve_initialisation
    from ragstereo.continual.presets import get_preset
    from ragstereo.continual.pretrain import pretrain, pretrain_curriculum
    from ragstereo.data.synthetic import RENDER_SIZES
    from ragstereo.tasks.task import task_of

    preset = get_preset(args.preset)
    preset = replace(preset, train=replace(preset.train, retexture=args.retexture))
    if args.crop is not None:
        frames = RENDER_SIZES[preset.name]
        if args.crop[0] > frames.height or args.crop[1] > frames.width:
            raise ValueError(f"--crop {args.crop[0]}x{args.crop[1]} is larger than the {preset.name} preset's frames "
                             f"({frames.height}x{frames.width})")
        preset = replace(preset, train=replace(preset.train, crop=tuple(args.crop)))
    if args.curriculum and args.source:
        raise ValueError("--curriculum sets each stage's source; leave out --source")
    if args.task == "detection" and (args.curriculum or args.source or args.retexture):
        raise ValueError("--task detection pretrains on object worlds: leave out --curriculum, --source and --retexture")
    preset = replace(preset, net=replace(preset.net, task=args.task))
    init = resolve_initialisation(args.init, preset.net)
    steps = args.steps or 10 * preset.train.steps
    seed_everything(args.seed)
    options = dict(supernet=not args.no_supernet, seed=args.seed, device=resolve_device(args.device, distributed=True),
                   pairs=args.pairs, supernet_steps=args.supernet_steps, init=init,
                   meta={"command": "ragstereo " + " ".join(sys.argv[1:])})
    with folder_lock(args.out, "pretraining folder"):
        if args.curriculum:
            summary = pretrain_curriculum(args.out, preset, steps, args.curriculum, **options)
            for stage in summary["curriculum"]["stages"][:-1]:
                print(f"stage {stage['stage']}: {stage['source']}, seed {stage['seed']} -> {stage['folder']}")
        else:
            summary = pretrain(args.out, preset, steps, source_name=args.source or SOURCE_NAMES[0], **options)
    metric = task_of(args.task).metric["epe"]
    for kind, run in summary["runs"].items():
        last = run["curve"][-1] if run["curve"] else {}
        print(f"{kind}: {run['steps']} steps on {summary['pairs']} pairs, {run['parameters']:,} parameters; "
              f"validation {metric} {last.get('val_epe', float('nan')):.3f} -> {args.out / kind / 'model'}")
        if kind == "supernet":
            print(f"base: the weight pool's base path -> {args.out / 'base' / 'model'}")
    print(f"curve: {args.out / 'pretrain.png'}")
    return 0
