"""``export``: ONNX graphs of a saved model's paths (and its router), checked against PyTorch."""

from __future__ import annotations

import argparse
from pathlib import Path

from ragstereo.cli.common import command, model_dir, size_type
from ragstereo.tasks.task import task_of


def _export_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="model folder (or a run folder holding model/)")
    p.add_argument("--out", type=Path, required=True, help="folder for the .onnx graphs and manifest.json")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--scene", action="append", help="export this scene's path (repeatable); default: every "
                       "scene's path of a routed model, else its one path")
    which.add_argument("--all-scenes", action="store_true", help="every scene's path")
    p.add_argument("--size", type=size_type, default=(48, 96), metavar="HxW", help="trace size, a multiple of the "
                   "stride (the graphs take any multiple of it)")
    p.add_argument("--no-check", action="store_true", help="skip running the graphs with onnxruntime against PyTorch")


@command("export", "ONNX graphs of a saved model's paths (extra ragstereo[onnx])")(_export_options)
def cmd_export(args: argparse.Namespace) -> int:
    from ragstereo.inference.export import check_export, export_model
    from ragstereo.core.locks import folder_lock
    from ragstereo.inference.model import load_model

    model, saved = load_model(model_dir(args.model), "cpu")
    scenes = model.paths if args.all_scenes else args.scene
    with folder_lock(args.out, "export folder"):
        manifest = export_model(model, args.out, scenes, args.size, weights=saved.get("weights"))
    print(f"wrote {', '.join(manifest['paths'].values())} and manifest.json to {args.out} "
          f"(inputs: H and W multiples of {manifest['stride']})")
    if not args.no_check:
        stride = manifest["stride"]
        sizes = [args.size, (args.size[0] + stride, args.size[1] + 2 * stride)]
        for scene, diff in check_export(model, args.out, sizes).items():
            if scene == "router":
                print(f"router.onnx: onnxruntime against PyTorch, largest reconstruction-error difference "
                      f"{diff:.2e} of the largest error, on a random left image of {args.size[0]}x{args.size[1]}")
                continue
            task = task_of(model.config)
            print(f"{scene}: onnxruntime against PyTorch, largest {task.output} difference {diff:.2e} {task.unit} "
                  f"over noise and shifted-texture pairs of {', '.join(f'{h}x{w}' for h, w in sizes)}")
    return 0
