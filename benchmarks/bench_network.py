"""Network speed on this machine, per preset size: parameters, forward latency, training step,
peak memory, and achieved GFLOP/s against a plain fp32 matmul measured in the same run.

    python benchmarks/bench_network.py [--presets smoke,cpu,paper] [--layouts whd,dhw] [--repeats 3]

Each (preset, layout) runs in a fresh subprocess so its peak resident memory is its own.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up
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


def measure(preset_name: str, layout: str, repeats: int) -> dict:
    import torch
    from dataclasses import replace
    from torch.utils.flop_counter import FlopCounterMode

    from ragstereo.nn.network import StereoNet, count_parameters
    from ragstereo.presets import get_preset

    torch.manual_seed(0)
    preset = get_preset(preset_name)
    cfg = replace(preset.net, volume_layout=layout)
    h, w = preset.train.crop
    bs = preset.train.batch_size
    net = StereoNet(cfg)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    x = torch.rand(bs, 3, h, w)

    def step():
        disp = net(x, x)
        opt.zero_grad()
        disp.mean().backward()
        opt.step()

    net.train()
    train_s = _median_time(step, repeats)
    net.eval()
    x1 = x[:1]
    with torch.inference_mode():
        fwd_s = _median_time(lambda: net(x1, x1), repeats)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        net(x1, x1)
    flops = counter.get_total_flops()
    return {"preset": preset_name, "layout": layout, "params": count_parameters(net), "crop": [h, w],
            "batch": bs, "maxdisp": cfg.maxdisp, "forward_s": fwd_s, "train_step_s": train_s,
            "forward_gflops": flops / 1e9, "forward_gflop_per_s": flops / fwd_s / 1e9,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--presets", default="smoke,cpu,paper")
    parser.add_argument("--layouts", default="whd,dhw")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        preset, layout = args.child.split(":")
        print(json.dumps(measure(preset, layout, args.repeats)))
        return
    peak = matmul_gflops()
    print(f"fp32 matmul 1024^3 on this machine: {peak:.1f} GFLOP/s")
    print(f"{'preset':7s} {'layout':6s} {'params':>9s} {'crop':>9s} {'b':>2s} {'maxd':>4s} {'fwd b1 s':>9s} "
          f"{'step s':>8s} {'GFLOP':>7s} {'GFLOP/s':>8s} {'% mm':>5s} {'peak MB':>8s}")
    for preset in args.presets.split(","):
        for layout in args.layouts.split(","):
            res = subprocess.run([sys.executable, __file__, "--child", f"{preset}:{layout}", "--repeats",
                                  str(args.repeats)], capture_output=True, text=True)
            if res.returncode != 0:
                print(f"{preset:7s} {layout:6s} failed: {res.stderr.strip().splitlines()[-1:]}")
                continue
            r = json.loads(res.stdout.strip().splitlines()[-1])
            print(f"{preset:7s} {layout:6s} {r['params']:9,d} {r['crop'][0]:>4d}x{r['crop'][1]:<4d} {r['batch']:2d} "
                  f"{r['maxdisp']:4d} {r['forward_s']:9.3f} {r['train_step_s']:8.3f} {r['forward_gflops']:7.2f} "
                  f"{r['forward_gflop_per_s']:8.2f} {100 * r['forward_gflop_per_s'] / peak:5.1f} {r['peak_rss_mb']:8.0f}")


if __name__ == "__main__":
    main()
