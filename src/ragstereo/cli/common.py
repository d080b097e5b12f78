"""What the commands share: the registry, argument types, the device, seeds, scenes and streams."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable

COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = {}


def command(name: str, help_text: str):
    """Register ``run(args) -> exit code`` under ``name``, with ``configure(parser)`` for its options."""
    def wrap(configure):
        def bind(run):
            COMMANDS[name] = (help_text, configure, run)
            return run
        return bind
    return wrap


def size_type(text: str) -> tuple[int, int]:
    try:
        h, w = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must read HxW, for example 120x264, got {text!r}")
    if h < 8 or w < 8:
        raise argparse.ArgumentTypeError(f"size {text} is too small (at least 8x8)")
    return h, w


def number(kind=float, at_least: float | None = None, above: float | None = None, at_most: float | None = None):
    """An argparse type: a finite ``kind`` (int or float), at least ``at_least`` / above ``above`` /
    at most ``at_most``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{kind.__name__} expected, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"a finite number expected, got {text!r}")
        if at_least is not None and value < at_least:
            raise argparse.ArgumentTypeError(f"at least {at_least:g} expected, got {text}")
        if above is not None and value <= above:
            raise argparse.ArgumentTypeError(f"more than {above:g} expected, got {text}")
        if at_most is not None and value > at_most:
            raise argparse.ArgumentTypeError(f"at most {at_most:g} expected, got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


PRESET_NAMES = ("smoke", "cpu", "paper")  # ragstereo.continual.presets.PRESETS, named here so that parsing imports no torch
SOURCE_NAMES = ("synthetic-flying", "synthetic-flying-planes", "synthetic-dots",  # data.benchmarks.PRETRAINING_SOURCES
                "synthetic-dots-surfaces", "synthetic-photo-planes")
CURRICULUM_NAMES = ("dots", "photos")  # continual.pretrain.CURRICULA
STUDY_NAMES = ("ablation", "reusability", "growth-trend", "router", "task-order", "permutations",  # analysis.studies.STUDIES
               "unseen", "repetition")


def scene_name(text: str) -> str:
    """An argparse type: a scene name that is safe as a file name (``core.files.checked_name``)."""
    from ragstereo.core.files import checked_name

    try:
        return checked_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def preset_option(p: argparse.ArgumentParser, **options) -> None:
    """``--preset``, default ``cpu`` unless ``options`` say otherwise."""
    p.add_argument("--preset", **{"default": "cpu", **options}, choices=list(PRESET_NAMES))


def device_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])


DISTRIBUTED_COMMANDS = ("run", "compare", "train", "pretrain")  # the ones that train under torchrun


def resolve_device(name: str, distributed: bool = False):
    """The device for ``--device``; for a ``distributed`` command under ``torchrun`` this joins the
    process group and gives the rank's own device (one process per GPU, or CPU processes with gloo).
    Any other command runs in one process whatever the environment says."""
    import torch

    from ragstereo.core.distributed import init_from_environment

    device = init_from_environment(name) if distributed else None
    if device is not None:
        return device
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda asked for, but no CUDA device is available")
    return torch.device(name)


def scene_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--benchmark", default="synthetic-weather")
    p.add_argument("--scene", help="scene name (default: the benchmark's first)")
    preset_option(p)
    p.add_argument("--data-root", type=Path, help="dataset folder (real benchmarks; synthetic: where to render)")
    p.add_argument("--seed", type=int, default=0)


def pick_scene(args):

    stream = load_stream(args.benchmark, args.data_root, args.preset, args.seed)
    if args.scene is None:
        return stream[0]
    for scene in stream:
        if scene.name == args.scene:
            return scene
    raise ValueError(f"benchmark {args.benchmark} has no scene {args.scene!r}; scenes: {[s.name for s in stream]}")


def load_stream(name: str, data_root, preset: str, seed: int):
    """``load_benchmark``, with rank 0 rendering a synthetic benchmark before the others read it."""
    from ragstereo.core import distributed
    from ragstereo.data.benchmarks import load_benchmark

    if not distributed.is_main():
        distributed.barrier()
    stream = load_benchmark(name, data_root, preset, seed, progress=distributed.is_main())
    if distributed.is_main():
        distributed.barrier()
    return stream


def model_dir(path: Path) -> Path:
    from ragstereo.core.checkpoint import model_folder

    return model_folder(path)
