"""The ``ragstereo`` command line. The only place that sees every option, prints, and sets seeds."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Callable

from ragstereo.data.formats import FormatError
from ragstereo.data.records import LayoutError

COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = {}


def command(name: str, help_text: str):
    """Register ``run(args) -> exit code`` under ``name``, with ``configure(parser)`` for its options."""
    def wrap(configure):
        def bind(run):
            COMMANDS[name] = (help_text, configure, run)
            return run
        return bind
    return wrap


def _size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must read HxW, for example 120x264, got {text!r}")
    if h < 8 or w < 8:
        raise argparse.ArgumentTypeError(f"size {text} is too small (at least 8x8)")
    return h, w


# ----------------------------------------------------------------------------------------------


def _benchmarks_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="machine-readable output")


@command("benchmarks", "list the named task streams")(_benchmarks_options)
def cmd_benchmarks(args: argparse.Namespace) -> int:
    from ragstereo.data.benchmarks import BENCHMARKS

    if args.json:
        print(json.dumps({n: {"description": b.description, "scenes": [s.name for s in b.scenes],
                              "synthetic": b.synthetic is not None} for n, b in BENCHMARKS.items()}, indent=2))
        return 0
    for name, bench in BENCHMARKS.items():
        kind = "embedded" if bench.synthetic is not None else "needs --data-root"
        print(f"{name:24s} [{kind}] {bench.description}")
    return 0


def _make_synthetic_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--benchmark", default="synthetic-weather", help="a synthetic benchmark (default synthetic-weather)")
    p.add_argument("--out", required=True, type=Path, help="folder to write (created; must be empty or absent)")
    p.add_argument("--preset", default="cpu", choices=["smoke", "cpu", "paper"])
    p.add_argument("--pairs", type=int, help="pairs per scene (split 80/20 into train/test)")
    p.add_argument("--size", type=_size, help="image size HxW")
    p.add_argument("--seed", type=int, default=0)


@command("make-synthetic", "render a procedural benchmark in the DrivingStereo layout")(_make_synthetic_options)
def cmd_make_synthetic(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ragstereo.data.benchmarks import get_benchmark
    from ragstereo.data.synthetic import write_scenes
    from ragstereo.presets import get_preset

    bench = get_benchmark(args.benchmark)
    if bench.synthetic is None:
        raise ValueError(f"{args.benchmark} is a real dataset; make-synthetic renders only: "
                         + ", ".join(n for n, b in _all_benchmarks().items() if b.synthetic))
    size = get_preset(args.preset).synthetic
    if args.size:
        size = replace(size, height=args.size[0], width=args.size[1])
    if args.pairs is not None:
        if args.pairs < 2:
            raise ValueError("--pairs must be at least 2 (one train and one test pair)")
        train = max(1, round(0.8 * args.pairs))
        size = replace(size, train=min(train, args.pairs - 1), test=args.pairs - min(train, args.pairs - 1))
    start = time.perf_counter()
    out = write_scenes(args.out, bench.synthetic, size, args.seed)
    meta = json.loads((out / "benchmark.json").read_text())
    print(f"wrote {len(bench.synthetic)} scenes x {size.train}+{size.test} pairs of {size.height}x{size.width} "
          f"to {out} in {time.perf_counter() - start:.1f} s")
    stats = meta.get("statistics", {})
    if stats:
        print(f"{'scene':12s} {'disparity':>9s} {'occluded':>9s} {'bright':>7s} {'contrast':>8s} {'sky':>6s}")
        for scene, s in stats.items():
            print(f"{scene:12s} {s['mean_disparity']:9.2f} {s['mean_occluded']:9.3f} {s['mean_brightness']:7.3f} "
                  f"{s['mean_contrast']:8.3f} {s['mean_sky']:6.3f}")
    return 0


def _all_benchmarks():
    from ragstereo.data.benchmarks import BENCHMARKS

    return BENCHMARKS


# ----------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from ragstereo import __version__

    parser = argparse.ArgumentParser(prog="ragstereo", description="Continual stereo matching with "
                                     "Reusable Architecture Growth (RAG).")
    parser.add_argument("--version", action="version", version=f"ragstereo {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, configure, _) in COMMANDS.items():
        configure(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.command is None:
        parser.print_help()
        return 2
    _, _, run = COMMANDS[args.command]
    try:
        return run(args)
    except (FormatError, LayoutError, FileExistsError, ValueError) as exc:
        print(f"ragstereo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
