"""Commands about data: list benchmarks, render the synthetic ones, the classical SGBM reference."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ragstereo.cli.common import command, number, pick_scene, preset_option, scene_options, size_type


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
    preset_option(p)
    p.add_argument("--pairs", type=int, help="pairs per scene (split 80/20 into train/test)")
    p.add_argument("--size", type=size_type, help="image size HxW")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stream-frames", type=int, help="frames of the scene-switching test stream written to "
                   "OUT/stream (0: none; default 8 for smoke, 40 for cpu, 200 for paper)")
    p.add_argument("--switch-every", type=int, default=5, help="stream frames per scene before it switches")


@command("make-synthetic", "render a procedural benchmark in the DrivingStereo layout")(_make_synthetic_options)
def cmd_make_synthetic(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ragstereo.data.benchmarks import BENCHMARKS, get_benchmark
    from ragstereo.data.synthetic import write_scenes, write_stream
    from ragstereo.continual.presets import get_preset

    bench = get_benchmark(args.benchmark)
    if bench.synthetic is None:
        raise ValueError(f"{args.benchmark} is a real dataset; make-synthetic renders only: "
                         + ", ".join(n for n, b in BENCHMARKS.items() if b.synthetic))
    size = get_preset(args.preset).synthetic
    if args.size:
        size = replace(size, height=args.size[0], width=args.size[1])
    if args.pairs is not None:
        if args.pairs < 2:
            raise ValueError("--pairs must be at least 2 (one train and one test pair)")
        train = max(1, round(0.8 * args.pairs))
        size = replace(size, train=min(train, args.pairs - 1), test=args.pairs - min(train, args.pairs - 1))
    if args.stream_frames is None:
        args.stream_frames = {"smoke": 8, "cpu": 40}.get(args.preset, 200)
    if args.stream_frames < 0 or args.switch_every < 1:
        raise ValueError("--stream-frames must be 0 or more and --switch-every at least 1")
    start = time.perf_counter()
    out = write_scenes(args.out, bench.synthetic, size, args.seed)
    if args.stream_frames:
        stream = write_stream(out, bench.synthetic, size, args.seed, args.stream_frames, args.switch_every)
        print(f"wrote a {args.stream_frames}-frame test stream switching scene every {args.switch_every} frames "
              f"to {stream} (frames.txt lists left, right, disparity, scene)")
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


def _sgbm_options(p: argparse.ArgumentParser) -> None:
    scene_options(p)
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--block", type=number(int, at_least=1, at_most=51), default=5,
                   help="SGBM block size, odd, 1-51 px (default 5)")


@command("sgbm", "evaluate OpenCV StereoSGBM on a scene with the same metrics")(_sgbm_options)
def cmd_sgbm(args: argparse.Namespace) -> int:
    from ragstereo.continual.presets import get_preset
    from ragstereo.data.benchmarks import disparity_range
    from ragstereo.inference.sgbm import check_block, evaluate_sgbm

    check_block(args.block)  # even sizes, before any scene is read
    scene = pick_scene(args)
    span = disparity_range(args.benchmark, get_preset(args.preset).net.maxdisp)
    res = evaluate_sgbm(getattr(scene, args.split), span, args.block)
    print(f"SGBM on {args.benchmark}/{scene.name} {args.split}: EPE {res['epe']:.3f} px, D1 {100 * res['d1']:.2f} % "
          f"over {res['images']} pairs ({res['ms_per_pair']:.0f} ms per pair)")
    return 0
