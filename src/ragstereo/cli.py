"""The ``ragstereo`` command line. The only place that sees every option, prints, and sets seeds."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Callable

from ragstereo.data.formats import FormatError
from ragstereo.checkpoint import CheckpointError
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
    p.add_argument("--stream-frames", type=int, help="frames of the scene-switching test stream written to "
                   "OUT/stream (0: none; default 8 for smoke, 40 for cpu, 200 for paper)")
    p.add_argument("--switch-every", type=int, default=5, help="stream frames per scene before it switches")


@command("make-synthetic", "render a procedural benchmark in the DrivingStereo layout")(_make_synthetic_options)
def cmd_make_synthetic(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ragstereo.data.benchmarks import BENCHMARKS, get_benchmark
    from ragstereo.data.synthetic import write_scenes, write_stream
    from ragstereo.presets import get_preset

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


# ----------------------------------------------------------------------------------------------
# Training, inference and the classical reference


def resolve_device(name: str):
    """The device for ``--device``; under ``torchrun`` this joins the process group and gives the
    rank's own device (one process per GPU, or CPU processes with gloo)."""
    import torch

    from ragstereo.distributed import init_from_environment

    device = init_from_environment(name)
    if device is not None:
        return device
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda asked for, but no CUDA device is available")
    return torch.device(name)


def _seed_everything(seed: int) -> None:
    import random

    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _scene_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--benchmark", default="synthetic-weather")
    p.add_argument("--scene", help="scene name (default: the benchmark's first)")
    p.add_argument("--preset", default="cpu", choices=["smoke", "cpu", "paper"])
    p.add_argument("--data-root", type=Path, help="dataset folder (real benchmarks; synthetic: where to render)")
    p.add_argument("--seed", type=int, default=0)


def _pick_scene(args):

    stream = load_stream(args.benchmark, args.data_root, args.preset, args.seed)
    if args.scene is None:
        return stream[0]
    for scene in stream:
        if scene.name == args.scene:
            return scene
    raise ValueError(f"benchmark {args.benchmark} has no scene {args.scene!r}; scenes: {[s.name for s in stream]}")


def _train_options(p: argparse.ArgumentParser) -> None:
    _scene_options(p)
    p.add_argument("--out", type=Path, required=True, help="run folder (model/, metrics.jsonl, config.yaml)")
    p.add_argument("--steps", type=int, help="training iterations (default: the preset's)")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--overwrite", action="store_true", help="replace a model already in --out")


@command("train", "train one model on one scene of a benchmark")(_train_options)
def cmd_train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import yaml

    from ragstereo.classical import mean_disparity_baseline
    from ragstereo.distributed import is_main
    from ragstereo.models import save_stereonet
    from ragstereo.nn.network import StereoNet, count_parameters
    from ragstereo.presets import get_preset
    from ragstereo.training import JsonlLog, evaluate, fit

    if (args.out / "model" / "manifest.json").exists() and not args.overwrite:
        raise FileExistsError(f"{args.out / 'model'} holds a model already; pass --overwrite to replace it")
    if args.steps is not None and args.steps < 1:
        raise ValueError("--steps must be at least 1")
    _seed_everything(args.seed)
    device = resolve_device(args.device)
    preset = get_preset(args.preset)
    config = replace(preset.train, steps=args.steps) if args.steps else preset.train
    scene = _pick_scene(args)
    net = StereoNet(preset.net).to(device)
    args.out.mkdir(parents=True, exist_ok=True)
    metrics_path = args.out / "metrics.jsonl"
    if metrics_path.exists() and is_main():
        metrics_path.unlink()
    resolved = {"command": "train", "benchmark": args.benchmark, "scene": scene.name, "preset": args.preset,
                "seed": args.seed, "device": str(device), "net": preset.net.to_dict(), "train": config.to_dict()}
    if is_main():
        (args.out / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    print(f"training on {args.benchmark}/{scene.name}: {len(scene.train)} train, {len(scene.val)} val, "
          f"{len(scene.test)} test pairs; {count_parameters(net):,} parameters; {config.steps} steps on {device}")
    history = fit(net, net, net.parameters(), scene.train, scene.val, config, preset.net.maxdisp, device,
                  seed=args.seed, logger=JsonlLog(metrics_path, scene=scene.name), desc=f"train {scene.name}")
    test = evaluate(net, scene.test, device, desc=f"test {scene.name}", module=net)
    baseline = mean_disparity_baseline(scene.train, scene.test)
    result = {"scene": scene.name, "test": test, "val": history["val"], "mean_disparity_baseline": baseline,
              "seconds": round(history["seconds"], 1), "parameters": count_parameters(net)}
    if is_main():
        save_stereonet(args.out / "model", net, {"scenes": [scene.name], "benchmark": args.benchmark,
                                                 "preset": args.preset, "test": test})
        (args.out / "results.json").write_text(json.dumps(result, indent=2))
    print(f"test {scene.name}: EPE {test['epe']:.3f} px, D1 {100 * test['d1']:.2f} % over {test['images']} pairs "
          f"(mean-disparity predictor: EPE {baseline['epe']:.3f} px, D1 {100 * baseline['d1']:.2f} %); "
          f"{history['seconds']:.0f} s of training; model in {args.out / 'model'}")
    return 0


def _run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--benchmark", default="synthetic-weather")
    p.add_argument("--method", default="rag", help="rag (default), finetune, ewc, icarl, expert-gate, "
                   "learn-to-grow, joint, moe")
    p.add_argument("--preset", default="cpu", choices=["smoke", "cpu", "paper"])
    p.add_argument("--out", type=Path, help="run folder (default runs/<benchmark>-<method>-<preset>); "
                   "an interrupted run there is resumed")
    p.add_argument("--data-root", type=Path)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, help="training iterations per scene (default: the preset's)")
    p.add_argument("--search-epochs", type=int, help="cell-search epochs per scene (0: base genotype)")
    p.add_argument("--growth-epochs", type=int, help="growth epochs per scene")
    p.add_argument("--c0", type=float, help="growth: iteration record of old units")
    p.add_argument("--gamma", type=float, help="growth: old units' probability over the new one's")
    p.add_argument("--score", choices=["error", "linear", "reuse"], help="growth validation score")
    p.add_argument("--phi-ratio", type=float, help="growth: target reused parameters / base parameters")
    p.add_argument("--supervision", default="supervised", choices=["supervised", "self"],
                   help="self: no training labels of the scenes; search and growth on the colour-transferred "
                   "proxy (synthetic-proxy), training with the photometric loss")
    p.add_argument("--no-colour-transfer", action="store_true", help="self mode: search and grow on the proxy "
                   "as it is (the ablation of the colour transfer)")
    p.add_argument("--pretrain-steps", type=int, help="self mode: supervised steps on the proxy")
    p.add_argument("--bf16", action="store_true", help="CUDA: bfloat16 autocast in training (CPU stays fp32)")
    p.add_argument("--ewc-lambda", type=float, help="EWC penalty weight")
    p.add_argument("--ewc-mode", choices=["separate", "online"], help="EWC: one Fisher per scene or one running")


def resolve_preset(args):
    """The preset with the command line's overrides applied (unset options keep the preset's values)."""
    from dataclasses import replace

    from ragstereo.presets import get_preset

    preset = get_preset(args.preset)
    if getattr(args, "steps", None):
        preset = replace(preset, train=replace(preset.train, steps=args.steps))
    if getattr(args, "bf16", False):
        preset = replace(preset, train=replace(preset.train, bf16=True))
    if getattr(args, "search_epochs", None) is not None:
        preset = replace(preset, search=replace(preset.search, epochs=args.search_epochs))
    growth = {k: getattr(args, a) for k, a in (("epochs", "growth_epochs"), ("c0", "c0"), ("gamma", "gamma"),
                                               ("score", "score"), ("phi_ratio", "phi_ratio"))
              if getattr(args, a, None) is not None}
    if growth:
        preset = replace(preset, growth=replace(preset.growth, **growth))
    baselines = {k: getattr(args, k) for k in ("ewc_lambda", "ewc_mode") if getattr(args, k, None) is not None}
    if baselines:
        preset = replace(preset, baselines=replace(preset.baselines, **baselines))
    if getattr(args, "supervision", "supervised") == "self":  # c0 and phi of self mode live in preset.selfsup
        selfsup = {k: v for k, v in growth.items() if k in ("c0", "phi_ratio")}
        if getattr(args, "no_colour_transfer", False):
            selfsup["transfer"] = False
        if getattr(args, "pretrain_steps", None) is not None:
            selfsup["pretrain_steps"] = args.pretrain_steps
        preset = replace(preset, selfsup=replace(preset.selfsup, **selfsup))
    return preset


def _run_method(method: str, preset, stream, out: Path, args, device) -> dict:
    """Run (or resume) one method over ``stream`` into ``out``; returns its results."""
    import yaml
    from dataclasses import asdict

    from ragstereo.continual.runner import run_stream
    from ragstereo.continual.strategies import StrategyContext, get_strategy
    from ragstereo.distributed import is_main
    from ragstereo.training import JsonlLog

    strategy_cls = get_strategy(method)
    out.mkdir(parents=True, exist_ok=True)
    resolved = {"command": "run", "benchmark": args.benchmark, "method": method, "preset": args.preset,
                "supervision": args.supervision, "seed": args.seed, "device": str(device),
                "scenes": [s.name for s in stream],
                "settings": json.loads(json.dumps(asdict(preset)))}
    if is_main():
        (out / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    proxy = None
    if args.supervision == "self":
        proxy = load_stream(preset.selfsup.proxy, None, args.preset, args.seed)[0]
    context = StrategyContext(preset, device, args.seed, JsonlLog(out / "metrics.jsonl", method=method),
                              progress=is_main(), supervision=args.supervision, proxy=proxy)
    print(f"{method} on {args.benchmark} ({len(stream)} scenes: {', '.join(s.name for s in stream)}), "
          f"preset {args.preset}, {device}; run folder {out}")
    return run_stream(strategy_cls(context), stream, out, args.benchmark, args.preset, args.seed, progress=is_main())


def load_stream(name: str, data_root, preset: str, seed: int):
    """``load_benchmark``, with rank 0 rendering a synthetic benchmark before the others read it."""
    from ragstereo import distributed
    from ragstereo.data.benchmarks import load_benchmark

    if not distributed.is_main():
        distributed.barrier()
    stream = load_benchmark(name, data_root, preset, seed, progress=distributed.is_main())
    if distributed.is_main():
        distributed.barrier()
    return stream


@command("run", "learn a benchmark's scenes in order with a continual method and evaluate")(_run_options)
def cmd_run(args: argparse.Namespace) -> int:
    from ragstereo.continual.runner import format_results
    from ragstereo.continual.strategies import get_strategy

    get_strategy(args.method)  # an unknown method fails before any data is rendered
    preset = resolve_preset(args)
    suffix = "-self" if args.supervision == "self" else ""
    out = args.out or Path("runs") / f"{args.benchmark}-{args.method}-{args.preset}{suffix}"
    _seed_everything(args.seed)
    device = resolve_device(args.device)
    stream = load_stream(args.benchmark, args.data_root, args.preset, args.seed)
    print(format_results(_run_method(args.method, preset, stream, out, args, device)))
    return 0


def _compare_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--benchmark", default="synthetic-weather")
    p.add_argument("--methods", default="all", help="all, or a comma-separated list of methods")
    p.add_argument("--preset", default="cpu", choices=["smoke", "cpu", "paper"])
    p.add_argument("--out", type=Path, default=Path("runs/compare"), help="one run folder per method inside; "
                   "finished runs are reused, interrupted ones resumed")
    p.add_argument("--data-root", type=Path)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, help="training iterations per scene (default: the preset's)")
    p.add_argument("--no-sgbm", action="store_true", help="leave out the classical SGBM row")
    p.add_argument("--supervision", default="supervised", choices=["supervised", "self"])


@command("compare", "run several continual methods on one benchmark and compare them")(_compare_options)
def cmd_compare(args: argparse.Namespace) -> int:
    from ragstereo.continual.strategies import STRATEGIES
    from ragstereo.distributed import is_main
    from ragstereo.report import markdown_table, method_row, write_comparison

    methods = list(STRATEGIES) if args.methods == "all" else [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in STRATEGIES]
    if unknown or not methods:
        raise ValueError(f"unknown methods {unknown}; known: {sorted(STRATEGIES)}")
    preset = resolve_preset(args)
    device = resolve_device(args.device)
    stream = load_stream(args.benchmark, args.data_root, args.preset, args.seed)
    results = []
    for method in methods:
        run_dir = args.out / method
        done = run_dir / "results.json"
        if done.is_file():
            res = json.loads(done.read_text())
            if ((res["benchmark"], res["preset"], res["scenes"], res.get("supervision", "supervised"))
                    != (args.benchmark, args.preset, [s.name for s in stream], args.supervision)):
                raise ValueError(f"{run_dir} holds a run of another benchmark, preset or supervision; "
                                 "choose a new --out")
            print(f"{method}: reusing {done}")
        else:
            _seed_everything(args.seed)
            res = _run_method(method, preset, stream, run_dir, args, device)
        results.append(res)
    sgbm = None if args.no_sgbm or not is_main() else _sgbm_rows(stream, preset.net.maxdisp, args.out / "sgbm.json")
    meta = {"benchmark": args.benchmark, "preset": args.preset, "seed": args.seed, "methods": methods,
            "supervision": args.supervision}
    if not is_main():
        return 0
    path = write_comparison(args.out, results, sgbm, meta)
    print(markdown_table([method_row(r) for r in results]))
    print(f"wrote {path}, comparison.json, last_row.png, matrices.png")
    return 0


def _sgbm_rows(stream, maxdisp: int, cache: Path) -> dict | None:
    """SGBM's error on every scene's test split (cached beside the comparison); None without OpenCV."""
    import importlib.util

    if cache.is_file():
        return json.loads(cache.read_text())
    if importlib.util.find_spec("cv2") is None:
        print("OpenCV is not installed (pip install 'ragstereo[sgbm]'): no SGBM row")
        return None
    from ragstereo.classical import evaluate_sgbm

    start = time.perf_counter()
    rows = [evaluate_sgbm(scene.test, maxdisp) for scene in stream]
    epe, d1 = [r["epe"] for r in rows], [r["d1"] for r in rows]
    data = {"scenes": [s.name for s in stream], "epe": epe, "d1": d1,
            "fae": {"epe": sum(epe) / len(epe), "d1": sum(d1) / len(d1)},
            "seconds": round(time.perf_counter() - start, 2)}
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps(data, indent=2))
    return data


def _report_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="a finished run folder (holding results.json)")


@command("report", "tables and plots of one finished run")(_report_options)
def cmd_report(args: argparse.Namespace) -> int:
    from ragstereo.report import write_report

    path = write_report(args.run)
    print(path.read_text().split("\n## Error matrix")[0])
    print(f"wrote {path}, matrix.png, last_row.png")
    return 0


def _predict_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="model folder (or a run folder holding model/)")
    p.add_argument("--left", type=Path, required=True)
    p.add_argument("--right", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True, help="disparity file; a colourised PNG is written beside it")
    p.add_argument("--format", choices=["png", "pfm", "npy"], help="default: from the --out suffix, else png")
    p.add_argument("--scene", help="continual models: force the path of this scene (default: the Scene Router "
                   "chooses; a model without a router runs the last scene's)")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])


def model_dir(path: Path) -> Path:
    return path / "model" if (path / "model" / "manifest.json").is_file() else path


@command("predict", "disparity of one stereo pair")(_predict_options)
def cmd_predict(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from ragstereo.data import formats
    from ragstereo.models import load_model

    device = resolve_device(args.device)
    left, right = formats.read_image(args.left), formats.read_image(args.right)
    if left.shape != right.shape:
        raise ValueError(f"left {left.shape[1]}x{left.shape[0]} and right {right.shape[1]}x{right.shape[0]} "
                         "images differ in size")
    fmt = args.format or (args.out.suffix.lstrip(".").lower() if args.out.suffix.lower() in (".png", ".pfm", ".npy")
                          else "png")
    out = args.out if args.out.suffix.lower() == f".{fmt}" else args.out.with_suffix(f".{fmt}")
    model, manifest = load_model(model_dir(args.model), device)
    if hasattr(model, "select"):
        if args.scene:
            model.select(args.scene)
    elif args.scene:
        raise ValueError("--scene applies to continual models with one path per scene; this model has one")
    to_t = lambda im: torch.from_numpy(np.ascontiguousarray(im.transpose(2, 0, 1)))[None].to(device)
    start = time.perf_counter()
    with torch.inference_mode():
        disp = model(to_t(left), to_t(right))[0].float().cpu().numpy()
    seconds = time.perf_counter() - start
    note = _path_note(model)
    disp = np.clip(disp, 0.0, None)
    formats.write_disparity(out, disp, fmt=fmt)
    colour = out.with_name(out.stem + "_color.png")
    formats.write_color_disparity(colour, disp, max_disp=manifest["model"]["config"]["maxdisp"])
    print(f"wrote {out} and {colour} ({disp.shape[1]}x{disp.shape[0]}, disparity {disp.min():.2f}..{disp.max():.2f} px, "
          f"{seconds * 1000:.0f} ms on {device}{note})")
    return 0


def _path_note(model) -> str:
    """How a continual model chose its path for the last frame (empty for a one-path model)."""
    if not hasattr(model, "select"):
        return ""
    route = getattr(model, "last_route", None)
    if model.scene is not None or route is None:
        return f", path of scene {model.scenes[model.scene]}"
    k = int(route.scene[0])
    errors = ", ".join(f"{name} {float(e):.4f}" for name, e in zip(model.scenes, route.errors[0]))
    note = f", routed to scene {model.scenes[k]} (reconstruction errors: {errors})"
    if bool(route.unknown[0]):
        note += (f"; the frame is unlike every known scene (calibrated error {float(route.z[0, k]):.1f} > "
                 f"{model.routers[next(iter(model.routers))].config.unknown_z}), answered with the closest path")
    return note


def _stream_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="model folder (or a run folder holding model/)")
    p.add_argument("--frames", type=Path, required=True,
                   help="a folder with left/ and right/ (optional disparity/), or a list file of "
                   "'left right [disparity [scene]]' lines (a folder holding frames.txt is read as one)")
    p.add_argument("--out", type=Path, required=True, help="output folder (created; must be empty or absent)")
    p.add_argument("--window", type=int, help="majority window over the last routing decisions "
                   "(default: the model's router setting; 1: off)")
    p.add_argument("--scene", help="force the path of this scene instead of routing")
    p.add_argument("--router", help="which of the model's routers decides (default: its first, the Scene Router; "
                   "expert-gate: the plain autoencoders)")
    p.add_argument("--format", default="png", choices=["png", "pfm", "npy"], help="disparity file format")
    p.add_argument("--oracle", action="store_true", help="run each frame's labelled scene's path (the reference "
                   "for the routed error; the router still runs and its choices are recorded)")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])


@command("stream", "continuous inference over a sequence of stereo frames, routed per frame")(_stream_options)
def cmd_stream(args: argparse.Namespace) -> int:
    from ragstereo.models import load_model
    from ragstereo.streaming import infer_stream, read_frames

    device = resolve_device(args.device)
    frames = read_frames(args.frames)
    model, _ = load_model(model_dir(args.model), device)
    if args.scene:
        if not hasattr(model, "select"):
            raise ValueError("--scene applies to continual models with one path per scene; this model has one")
        model.select(args.scene)
    if args.router:
        if not hasattr(model, "use_router"):
            raise ValueError("--router applies to continual models with routers")
        model.use_router(args.router)
    routers = getattr(model, "routers", None)
    window = args.window or (next(iter(routers.values())).config.window if routers else 1)
    s = infer_stream(model, frames, args.out, device, window, args.format, oracle=args.oracle)
    print(f"{s['frames']} frames -> {args.out} (disparity/, color/, frames.csv, summary.json)")
    print("paths chosen: " + ", ".join(f"{k} {v}" for k, v in s["chosen"].items())
          + (f"; {s['unknown_frames']} frames unlike every known scene" if "unknown_frames" in s else ""))
    print(f"latency per frame: routing {s['route_ms']:.1f} ms + stereo {s['stereo_ms']:.1f} ms "
          f"(routing overhead {100 * s['routing_overhead']:.1f} %) on {device}")
    if "accuracy" in s and s.get("oracle"):
        print(f"oracle paths (each frame's labelled scene); the router chose right on {100 * s['accuracy_raw']:.1f} % "
              "of the frames")
    elif "accuracy" in s:
        print(f"routing accuracy {100 * s['accuracy']:.1f} % (window {s['window']}; per-frame decision "
              f"{100 * s['accuracy_raw']:.1f} %); {s['switches']} scene switches, followed after "
              f"{s['switch_delay_frames']:.2f} frames on average")
    if s.get("frames_of_unseen_scenes"):
        print(f"{s['frames_of_unseen_scenes']} frames are labelled with scenes the model never learned")
    if "epe" in s:
        print(f"EPE {s['epe']:.3f} px, D1 {100 * s['d1']:.2f} % over the frames with ground truth")
    return 0


def _evaluate_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, required=True, help="model folder (or a run folder holding model/)")
    p.add_argument("--benchmark", default="synthetic-weather")
    p.add_argument("--preset", default="cpu", choices=["smoke", "cpu", "paper"])
    p.add_argument("--data-root", type=Path)
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])


@command("evaluate", "EPE / D1 of a trained model on every scene of a benchmark")(_evaluate_options)
def cmd_evaluate(args: argparse.Namespace) -> int:
    import torch

    from ragstereo.models import load_model, model_scenes
    from ragstereo.training import evaluate

    device = resolve_device(args.device)
    model, manifest = load_model(model_dir(args.model), device)
    stream = load_stream(args.benchmark, args.data_root, args.preset, args.seed)
    trained = model_scenes(manifest)
    rows = {}
    with torch.inference_mode():
        for scene in stream:
            if hasattr(model, "select") and scene.name in model.scenes:
                model.select(scene.name)  # a continual model runs each known scene's own path
            rows[scene.name] = evaluate(model, getattr(scene, args.split), device, desc=f"{args.split} {scene.name}")
    print(f"model trained on {', '.join(trained) or '?'}; {args.benchmark} {args.split} split")
    for name, r in rows.items():
        print(f"{name:14s} EPE {r['epe']:7.3f} px   D1 {100 * r['d1']:6.2f} %   ({r['images']} pairs)")
    return 0


def _sgbm_options(p: argparse.ArgumentParser) -> None:
    _scene_options(p)
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--block", type=int, default=5, help="SGBM block size (odd)")


@command("sgbm", "evaluate OpenCV StereoSGBM on a scene with the same metrics")(_sgbm_options)
def cmd_sgbm(args: argparse.Namespace) -> int:
    from ragstereo.classical import evaluate_sgbm
    from ragstereo.presets import get_preset

    scene = _pick_scene(args)
    maxdisp = get_preset(args.preset).net.maxdisp
    res = evaluate_sgbm(getattr(scene, args.split), maxdisp, args.block)
    print(f"SGBM on {args.benchmark}/{scene.name} {args.split}: EPE {res['epe']:.3f} px, D1 {100 * res['d1']:.2f} % "
          f"over {res['images']} pairs ({res['ms_per_pair']:.0f} ms per pair)")
    return 0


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
    if int(os.environ.get("RANK", "0")) > 0:  # under torchrun only rank 0 speaks
        sys.stdout = open(os.devnull, "w")
    try:
        return run(args)
    except (FormatError, LayoutError, CheckpointError, FileExistsError, FileNotFoundError, ValueError,
            RuntimeError) as exc:
        print(f"ragstereo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
