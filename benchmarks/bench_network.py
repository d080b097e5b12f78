"""Network speed on this machine, per preset: training step, batch-1 inference, achieved GFLOP/s
and their share of a plain fp32 matmul measured in the same run, peak memory, and (``--profile``)
the ops that take the time.

    python benchmarks/bench_network.py [--presets smoke,cpu] [--precisions fp32,bf16]
        [--against 94ddcfc] [--infer-size 120x264,375x1242,500x740] [--repeats 5] [--profile]
        [--stream 8]

The training step is the one the runner takes: its Adam, smooth L1 against a target disparity, a batch
of the preset's crops, channels-last volumes. Inference is one pair at each ``--infer-size`` (H x W:
the size the speed work started at, a KITTI frame, the Middlebury Motorcycle pair) under
``torch.inference_mode``. ``bf16`` runs both in the package's autocast context
(``train.precision.precision``: bfloat16 with fp32 weights, or float32 where the CPU has no
bfloat16 instructions, marked ``fp32*``; plain ``torch.autocast`` for revisions without it), with ``malloc``
set as the commands set it (``core.memory.keep_freed_memory``; ``RAGSTEREO_MALLOC=default`` measures glibc's
default instead), and counts each pass's minor page faults.
``--against REV`` measures the same with the package as it was at commit REV (``git archive`` into
a temporary folder), each measurement in its own subprocess, alternating, so the speed-up column
compares runs on the same machine at the same time. ``--stream N`` also times ``ragstereo.stream``
with the shipped base over N frames of 375 x 1242 (this tree only): frames per second after the
first frame. ``--predict N`` times ``ragstereo predict`` on a 375 x 1242 pair (the Middlebury Motorcycle
pair resized, or textured noise without scikit-image) in N fresh processes each, with its defaults and
with ``--scale 1``, each on onnxruntime (the default engine for the shipped base) and on PyTorch,
beside ``python -c "import torch"`` and ``ragstereo --help``: wall time, the network's passes as
printed, and the rest (start-up, loading, reading and writing).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def matmul_gflops(n: int = 1024, repeats: int = 5) -> float:
    import torch

    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n**3 / _median_time(lambda: a @ b, repeats) / 1e9


def _top_ops(run, steps: int = 2, top: int = 8) -> list[tuple[str, float]]:
    """The ``top`` ops by self CPU time over ``steps`` calls of ``run``, with their share of the total."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            run()
    events = [e for e in prof.key_averages() if e.self_cpu_time_total > 0]
    total = sum(e.self_cpu_time_total for e in events)
    events.sort(key=lambda e: -e.self_cpu_time_total)
    return [(e.key, e.self_cpu_time_total / total) for e in events[:top]]


def _count_mkldnn_convolutions() -> None:
    """FlopCounterMode counts ``aten.convolution``; the package may call oneDNN's op directly."""
    import torch
    from torch.utils.flop_counter import conv_flop_count, register_flop_formula

    @register_flop_formula(torch.ops.aten.mkldnn_convolution)
    def _flops(x_shape, w_shape, *args, out_shape=None, **kwargs) -> int:
        return conv_flop_count(x_shape, w_shape, out_shape, transposed=False)


def measure(preset_name: str, precision: str, infer_sizes: list[tuple[int, int]], repeats: int,
            profile: bool) -> dict:
    import torch
    import torch.nn.functional as F
    from torch.utils.flop_counter import FlopCounterMode

    import ragstereo
    from ragstereo.nn.network import StereoNet, count_parameters
    from ragstereo.continual.presets import get_preset

    _count_mkldnn_convolutions()
    try:  # malloc as the commands set it (core.memory); a revision before it measures glibc's default
        from ragstereo.core.memory import keep_freed_memory
        keep_freed_memory()
    except ImportError:
        pass
    torch.manual_seed(0)
    preset = get_preset(preset_name)
    cfg = preset.net
    h, w = preset.train.crop
    bs = preset.train.batch_size
    net = StereoNet(cfg)
    try:  # the runner's optimizer (fused Adam since this benchmark's revision; plain Adam before)
        from ragstereo.train.trainer import make_optimizer
        opt = make_optimizer(list(net.parameters()), preset.train)
    except ImportError:
        opt = torch.optim.Adam(net.parameters(), preset.train.lr)
    x = torch.rand(bs, 3, h, w)
    target = torch.rand(bs, h, w) * (cfg.maxdisp - 1)
    bf16 = precision == "bf16"
    try:  # the package's context: falls back to float32 on a CPU without bfloat16 instructions
        from ragstereo.train.precision import cpu_has_fast_bf16, precision as context
        fell_back = bf16 and not cpu_has_fast_bf16()
        autocast = lambda: context(torch.device("cpu"), bf16)  # noqa: E731
    except ImportError:
        fell_back = False
        autocast = lambda: torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)  # noqa: E731

    def step():
        with autocast():
            loss = F.smooth_l1_loss(net(x, x).float(), target)
        opt.zero_grad()
        loss.backward()
        opt.step()

    net.train()
    train_s = _median_time(step, repeats)
    with FlopCounterMode(display=False) as counter:
        step()
    train_flops = counter.get_total_flops()
    train_ops = _top_ops(step) if profile else []

    net.eval()
    runs = []
    for size in infer_sizes:
        xi = torch.rand(1, 3, *size)

        def run(xi=xi):
            with torch.inference_mode(), autocast():
                net(xi, xi)

        run()  # warm-up
        runs.append(run)
    times, faults = [[] for _ in runs], [[] for _ in runs]
    for _ in range(repeats):  # the sizes in turn, so a slow spell of the machine touches each size alike
        for run, spent, faulted in zip(runs, times, faults):
            before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            start = time.perf_counter()
            run()
            spent.append(time.perf_counter() - start)
            faulted.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    infer = []
    for size, run, spent, faulted in zip(infer_sizes, runs, times, faults):
        with FlopCounterMode(display=False) as counter:
            run()
        infer.append({"size": list(size), "s": statistics.median(spent), "gflop": counter.get_total_flops() / 1e9,
                      "faults": statistics.median(faulted),
                      "ops": _top_ops(run) if profile else []})
    return {"preset": preset_name, "precision": "fp32*" if fell_back else precision, "params": count_parameters(net),
            "crop": [h, w], "batch": bs, "maxdisp": cfg.maxdisp, "train_step_s": train_s,
            "train_gflop": train_flops / 1e9, "infer": infer, "train_ops": train_ops,
            "source": str(Path(ragstereo.__file__).parents[1]),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def measure_stream(frames: int, size: tuple[int, int] = (375, 1242)) -> dict:
    """``ragstereo.stream`` with the shipped base over ``frames`` pairs of ``size`` (textured noise, the
    right view shifted by 16 px): the whole call's wall time (loading, reading, the passes, writing) and
    the median of the per-frame network times its ``frames.csv`` records after the first frame."""
    import csv

    import numpy as np
    from PIL import Image

    import ragstereo
    from ragstereo.inference.pretrained import shipped_base_model

    base = np.random.default_rng(0).integers(0, 256, (size[0], size[1] + 16, 3), dtype=np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        for view, cols in (("left", slice(16, None)), ("right", slice(None, -16))):
            (Path(tmp) / view).mkdir()
            for k in range(frames):
                Image.fromarray(np.roll(base, k, axis=1)[:, cols]).save(Path(tmp) / view / f"{k:04d}.png")
        start = time.perf_counter()
        ragstereo.stream(shipped_base_model(), tmp, Path(tmp) / "out", progress=False)
        wall = time.perf_counter() - start
        with open(Path(tmp) / "out" / "frames.csv") as fh:
            per_frame = [float(row["total_ms"]) / 1000 for row in csv.DictReader(fh)]
    return {"frames": frames, "size": list(size), "wall_s": wall,
            "frame_s": statistics.median(per_frame[1:] or per_frame)}


def _kitti_sized_pair(folder: Path, size: tuple[int, int] = (375, 1242)) -> tuple[Path, Path]:
    """A stereo pair of ``size`` in ``folder``: Motorcycle resized (scikit-image), else shifted noise."""
    import numpy as np
    from PIL import Image

    try:
        from skimage import data

        views = data.stereo_motorcycle()[:2]
    except ImportError:
        base = np.random.default_rng(0).integers(0, 256, (size[0], size[1] + 16, 3), dtype=np.uint8)
        views = base[:, 16:], base[:, :-16]
    paths = folder / "left.png", folder / "right.png"
    for path, view in zip(paths, views):
        Image.fromarray(view).resize((size[1], size[0]), Image.BICUBIC).save(path)
    return paths


def measure_predict(runs: int) -> list[tuple[str, list[float], list[float]]]:
    """(what, wall times, the network's printed pass times) of ``runs`` fresh processes each."""
    import re

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        left, right = _kitti_sized_pair(Path(tmp))
        predict = [sys.executable, "-m", "ragstereo.cli", "predict", "--left", str(left), "--right", str(right),
                   "--out", str(Path(tmp) / "out.png")]
        torch_engine = ["--engine", "torch"]
        jobs = (("python -c 'import torch'", [sys.executable, "-c", "import torch"]),
                ("ragstereo --help", [sys.executable, "-m", "ragstereo.cli", "--help"]),
                ("predict (defaults: the scale chosen, onnxruntime)", predict),
                ("predict --engine torch", predict + torch_engine),
                ("predict --scale 1 (onnxruntime)", predict + ["--scale", "1"]),
                ("predict --scale 1 --engine torch", predict + ["--scale", "1"] + torch_engine))
        for label, cmd in jobs:
            walls, passes = [], []
            for _ in range(runs):
                start = time.perf_counter()
                res = subprocess.run(cmd, capture_output=True, text=True, check=True)
                walls.append(time.perf_counter() - start)
                printed = re.search(r", (\d+) ms on ", res.stdout)
                if printed:
                    passes.append(int(printed.group(1)) / 1000)
            rows.append((label, walls, passes))
    return rows


def _child(job: str, args, src: Path | None) -> dict | str:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, __file__, "--child", job, "--repeats", str(args.repeats), "--infer-size", args.infer_size,
           "--stream", str(args.stream)]
    if args.profile:
        cmd.append("--profile")
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        return (res.stderr.strip().splitlines() or ["no output"])[-1]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _export(rev: str, into: Path) -> Path:
    """The package's sources at ``rev`` under ``into``; returns the folder to put on PYTHONPATH."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src/ragstereo"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into / "src"


def _row(label: str, r: dict, peak: float, base: dict | None) -> str:
    train_rate = r["train_gflop"] / r["train_step_s"]
    cells = [f"{r['preset']:6s} {r['precision']:5s} {label:10s} {r['params']:9,d} {r['train_step_s']:8.3f} "
             f"{train_rate:7.1f} {100 * train_rate / peak:5.1f}"]
    if base is not None:
        cells.append(f"{base['train_step_s'] / r['train_step_s']:5.2f}x")
    small = r["infer"][0]
    for k, inf in enumerate(r["infer"]):
        h, w = inf["size"]
        per_px = inf["s"] / (h * w) / (small["s"] / (small["size"][0] * small["size"][1]))
        cells.append(f"| {inf['s']:7.3f} {1e6 * inf['s'] / (h * w):6.2f} {per_px:5.2f} {100 * inf['gflop'] / inf['s'] / peak:5.1f}"
                     f" {inf.get('faults', 0) / 1000:5.0f}")
        if base is not None:
            cells.append(f"{base['infer'][k]['s'] / inf['s']:5.2f}x")
    cells.append(f"| {r['peak_rss_mb']:7.0f}")
    return " ".join(cells)


def _print_ops(label: str, r: dict) -> None:
    parts = [("train", r["train_ops"])] + [("x".join(map(str, i["size"])), i["ops"]) for i in r["infer"]]
    for part, top in parts:
        ops = ", ".join(f"{name.removeprefix('aten::')} {100 * share:.0f} %" for name, share in top)
        print(f"  {label} {r['preset']} {r['precision']} {part}: {ops}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--presets", default="smoke,cpu")
    parser.add_argument("--precisions", default="fp32,bf16")
    parser.add_argument("--against", help="also measure the package at this git revision (e.g. 94ddcfc)")
    parser.add_argument("--infer-size", default="120x264,375x1242,500x740",
                        help="H x W of the batch-1 inference pairs, comma-separated (the first is the per-pixel reference)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", action="store_true", help="print the top ops of each measurement")
    parser.add_argument("--stream", type=int, default=0, metavar="N",
                        help="also time ragstereo.stream with the shipped base over N frames of 375 x 1242")
    parser.add_argument("--predict", type=int, default=0, metavar="N",
                        help="also time ragstereo predict on a 375 x 1242 pair in N fresh processes")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    sizes = [tuple(int(v) for v in size.lower().split("x")) for size in args.infer_size.split(",")]
    if args.child:
        if args.child == "stream":
            print(json.dumps(measure_stream(args.stream)))
            return
        preset, precision = args.child.split(":")
        print(json.dumps(measure(preset, precision, sizes, args.repeats, args.profile)))
        return
    import torch

    peak = matmul_gflops()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU capability "
          f"{torch.backends.cpu.get_cpu_capability()}; fp32 matmul 1024^3: {peak:.1f} GFLOP/s; train step: batch of "
          f"the preset's crops; inference: batch 1, per size: s, us/px, per-px vs the first size, % of matmul, "
          f"thousands of minor page faults a pass; "
          f"fp32* = bf16 asked, float32 run (no bfloat16 instructions)")
    vs = "  vs" if args.against else ""
    print(f"{'preset':6s} {'prec':5s} {'code':10s} {'params':>9s} {'step s':>8s} {'GFLOP/s':>7s} {'% mm':>5s}{vs}"
          + "".join(f" | {'x'.join(map(str, sz)):>33s}{vs}" for sz in sizes) + " | peak MB")
    with tempfile.TemporaryDirectory() as tmp:
        old_src = _export(args.against, Path(tmp)) if args.against else None
        for preset in filter(None, args.presets.split(",")):  # --presets "" measures only what is asked below
            for precision in args.precisions.split(","):
                job = f"{preset}:{precision}"
                base = _child(job, args, old_src) if old_src else None
                now = _child(job, args, None)
                for label, r, ref in ((args.against, base, None), ("this tree", now, base)):
                    if r is None:
                        continue
                    if isinstance(r, str):
                        print(f"{preset:6s} {precision:5s} {label:10s} failed: {r}")
                        continue
                    print(_row(label, r, peak, ref if isinstance(ref, dict) else None))
                for label, r in ((args.against, base), ("this tree", now)):
                    if isinstance(r, dict) and args.profile:
                        _print_ops(label, r)
    if args.stream:
        r = _child("stream", args, None)
        if isinstance(r, str):
            print(f"stream failed: {r}")
        else:
            print(f"stream, shipped base, {r['frames']} frames of {r['size'][0]} x {r['size'][1]}: "
                  f"{r['frames'] / r['wall_s']:.2f} frames/s over the whole call ({r['wall_s']:.1f} s, loading and "
                  f"files included), {1 / r['frame_s']:.2f} frames/s from the network's time per frame "
                  f"({r['frame_s']:.3f} s, median after the first)")
    if args.predict:
        print(f"fresh processes on a 375 x 1242 pair, {args.predict} each: wall median [range]; the network's passes "
              "as printed; the rest (start-up, loading, reading, writing)")
        for label, walls, passes in measure_predict(args.predict):
            line = f"  {label}: {statistics.median(walls):.2f} s [{min(walls):.2f}-{max(walls):.2f}]"
            if passes:
                rest = [w - p for w, p in zip(walls, passes)]
                line += (f"; passes {statistics.median(passes):.2f} s; the rest {statistics.median(rest):.2f} s "
                         f"[{min(rest):.2f}-{max(rest):.2f}]")
            print(line)


if __name__ == "__main__":
    main()
