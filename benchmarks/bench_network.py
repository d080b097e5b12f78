"""Network speed on this machine, per preset: training step, batch-1 inference, achieved GFLOP/s
and their share of a plain fp32 matmul measured in the same run, peak memory, and (``--profile``)
the ops that take the time.

    python benchmarks/bench_network.py [--presets smoke,cpu] [--precisions fp32,bf16]
        [--against 94ddcfc] [--infer-size 120x264] [--repeats 5] [--profile]

The training step is the one the runner takes: its Adam, smooth L1 against a target disparity, a batch
of the preset's crops, channels-last volumes. Inference is one pair at ``--infer-size`` under
``torch.inference_mode``. ``bf16`` wraps both in ``torch.autocast("cpu", torch.bfloat16)``
(fp32 weights). ``--against REV`` measures the same with the package as it was at commit REV
(``git archive`` into a temporary folder), each measurement in its own subprocess, alternating,
so the speed-up column compares runs on the same machine at the same time.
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


def measure(preset_name: str, precision: str, infer_size: tuple[int, int], repeats: int, profile: bool) -> dict:
    import torch
    import torch.nn.functional as F
    from torch.utils.flop_counter import FlopCounterMode

    import ragstereo
    from ragstereo.nn.network import StereoNet, count_parameters
    from ragstereo.continual.presets import get_preset

    _count_mkldnn_convolutions()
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
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16")

    def step():
        with autocast:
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
    xi = torch.rand(1, 3, *infer_size)

    def infer():
        with torch.inference_mode(), autocast:
            net(xi, xi)

    infer_s = _median_time(infer, repeats)
    with FlopCounterMode(display=False) as counter:
        infer()
    infer_flops = counter.get_total_flops()
    infer_ops = _top_ops(infer) if profile else []
    return {"preset": preset_name, "precision": precision, "params": count_parameters(net), "crop": [h, w],
            "batch": bs, "maxdisp": cfg.maxdisp, "infer_size": list(infer_size), "train_step_s": train_s,
            "train_gflop": train_flops / 1e9, "infer_s": infer_s, "infer_gflop": infer_flops / 1e9,
            "train_ops": train_ops, "infer_ops": infer_ops, "source": str(Path(ragstereo.__file__).parents[1]),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _child(job: str, args, src: Path | None) -> dict | str:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, __file__, "--child", job, "--repeats", str(args.repeats), "--infer-size", args.infer_size]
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
    infer_rate = r["infer_gflop"] / r["infer_s"]
    speed = ""
    if base is not None:
        speed = f" {base['train_step_s'] / r['train_step_s']:6.2f}x {base['infer_s'] / r['infer_s']:6.2f}x"
    return (f"{r['preset']:6s} {r['precision']:5s} {label:10s} {r['params']:9,d} {r['train_step_s']:8.3f} "
            f"{train_rate:8.1f} {100 * train_rate / peak:5.1f} {r['infer_s']:8.3f} {infer_rate:8.1f} "
            f"{100 * infer_rate / peak:5.1f} {r['peak_rss_mb']:7.0f}{speed}")


def _print_ops(label: str, r: dict) -> None:
    for part in ("train", "infer"):
        ops = ", ".join(f"{name.removeprefix('aten::')} {100 * share:.0f} %" for name, share in r[f"{part}_ops"])
        print(f"  {label} {r['preset']} {r['precision']} {part}: {ops}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--presets", default="smoke,cpu")
    parser.add_argument("--precisions", default="fp32,bf16")
    parser.add_argument("--against", help="also measure the package at this git revision (e.g. 94ddcfc)")
    parser.add_argument("--infer-size", default="120x264", help="H x W of the batch-1 inference pair")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", action="store_true", help="print the top ops of each measurement")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    size = tuple(int(v) for v in args.infer_size.lower().split("x"))
    if args.child:
        preset, precision = args.child.split(":")
        print(json.dumps(measure(preset, precision, size, args.repeats, args.profile)))
        return
    import torch

    peak = matmul_gflops()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; fp32 matmul 1024^3: {peak:.1f} GFLOP/s; "
          f"train step: batch of the preset's crops; inference: batch 1 at {size[0]} x {size[1]}")
    print(f"{'preset':6s} {'prec':5s} {'code':10s} {'params':>9s} {'step s':>8s} {'GFLOP/s':>8s} {'% mm':>5s} "
          f"{'infer s':>8s} {'GFLOP/s':>8s} {'% mm':>5s} {'peak MB':>7s}" + ("  step  infer" if args.against else ""))
    with tempfile.TemporaryDirectory() as tmp:
        old_src = _export(args.against, Path(tmp)) if args.against else None
        for preset in args.presets.split(","):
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


if __name__ == "__main__":
    main()
