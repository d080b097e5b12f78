"""One prepared check of the GPU path: does it work, and how fast is it?

    python benchmarks/gpu_check.py [--device cuda|cpu] [--quick] [--out DIR]

Every step runs in this one process (the smoke runs and torchrun as child processes), is timed and
printed as a row of one table; a failing step is reported with its error and the next one runs:

1. the ``paper`` preset's network: a forward pass and a training step at the paper's crop and
   batch, fp32 and under autocast (bf16; on CUDA also fp16 with a grad scaler); peak memory;
2. the ``cpu`` preset's network: a training step at its batch, and batch-1 inference on a KITTI
   frame (384 x 1248), fp32 and autocast, against the CPU's answer on the same weights;
3. a smoke continual run (``ragstereo run --preset smoke``) on the device against the same run on
   the CPU (their error matrices, largest difference);
4. ``torchrun --nproc-per-node N`` over the visible GPUs (1 on a CPU) on the smoke preset, against
   the single-process run;
5. an ONNX export of the cpu network, checked with onnxruntime's CUDA provider where it is
   installed (else the CPU's).

``--quick`` runs the same steps at smoke sizes (the smoke network, small crops and frames, two scenes): on a
CPU it finishes in about a minute, and a test runs it. The table goes to stdout and, as
markdown, to ``OUT/gpu_check.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import traceback
from contextlib import nullcontext
from pathlib import Path

import torch

from ragstereo.continual.presets import get_preset
from ragstereo.inference.model import OnePath
from ragstereo.nn.network import StereoNet
from ragstereo.tasks.losses import supervised_loss

ROWS: list[tuple[str, str, str]] = []  # (step, result, seconds)
TOLERANCE_PX = 0.5  # a smoke run's error matrices on the device and on the CPU, and under torchrun, agree within this


def step(name: str):
    """Run the decorated function now as one row of the table; an exception becomes a FAILED row."""

    def run(fn):
        start = time.perf_counter()
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 - a failing step is reported and the next one runs
            result = f"FAILED: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            traceback.print_exc(file=sys.stderr)
        ROWS.append((name, result, f"{time.perf_counter() - start:.1f}"))
        print(f"| {name} | {result} | {ROWS[-1][2]} |", flush=True)
        return fn

    return run


def synchronise(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def peak_memory(device: torch.device) -> str:
    if device.type == "cuda":
        return f"{torch.cuda.max_memory_allocated() / 2**30:.2f} GiB"
    import resource

    return f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB RSS"


def autocast(device: torch.device, dtype: torch.dtype | None):
    return nullcontext() if dtype is None else torch.autocast(device.type, dtype=dtype)


def timed_train_step(net: StereoNet, batch: int, crop: tuple[int, int], device: torch.device,
                     dtype: torch.dtype | None, repeats: int) -> tuple[float, float]:
    """Seconds per forward pass and per training step (mean of ``repeats`` after one warm-up)."""
    net.train()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)
    scaler = torch.amp.GradScaler("cuda") if dtype == torch.float16 else None
    left, right = torch.rand(2, batch, 3, *crop, device=device)
    target = torch.rand(batch, *crop, device=device) * net.config.maxdisp * 0.8
    valid = torch.ones_like(target, dtype=torch.bool)
    times = {"forward": [], "step": []}
    for k in range(repeats + 1):
        synchronise(device)
        t0 = time.perf_counter()
        with torch.no_grad(), autocast(device, dtype):
            net(left, right)
        synchronise(device)
        t1 = time.perf_counter()
        with autocast(device, dtype):
            loss = supervised_loss(net(left, right).float(), target, valid, net.config.maxdisp)
        optimizer.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.step(optimizer)
            scaler.update()
        else:
            loss.backward()
            optimizer.step()
        synchronise(device)
        if k:  # the first is the warm-up
            times["forward"].append(t1 - t0)
            times["step"].append(time.perf_counter() - t1)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"the loss is {float(loss)}")
    return sum(times["forward"]) / repeats, sum(times["step"]) / repeats


def dtypes(device: torch.device) -> list[tuple[str, torch.dtype | None]]:
    out = [("fp32", None), ("bf16", torch.bfloat16)]
    return out + [("fp16 + grad scaler", torch.float16)] if device.type == "cuda" else out


def network_steps(name: str, preset_name: str, device: torch.device, crop, batch: int, repeats: int) -> None:
    config = get_preset(preset_name).net
    for label, dtype in dtypes(device):
        @step(f"{name} ({preset_name} net, batch {batch}, {crop[0]}x{crop[1]}), {label}")
        def _():
            if device.type == "cuda":
                torch.cuda.reset_peak_memory_stats()
            torch.manual_seed(0)
            net = StereoNet(config).to(device)
            forward, train = timed_train_step(net, batch, crop, device, dtype, repeats)
            return f"forward {forward * 1000:.0f} ms, train step {train * 1000:.0f} ms, peak {peak_memory(device)}"


def inference_step(preset_name: str, device: torch.device, size: tuple[int, int]) -> None:
    config = get_preset(preset_name).net
    torch.manual_seed(0)
    reference_net = StereoNet(config).eval()
    left, right = torch.rand(2, 1, 3, *size)
    with torch.no_grad():
        reference = reference_net(left, right)
    for label, dtype in dtypes(device)[:2]:
        @step(f"inference ({preset_name} net, batch 1, {size[0]}x{size[1]}), {label}, against the CPU's fp32")
        def _():
            net = StereoNet(config).eval()
            net.load_state_dict(reference_net.state_dict())
            net = net.to(device)
            with torch.no_grad(), autocast(device, dtype):
                net(left.to(device), right.to(device))  # warm-up
                synchronise(device)
                t0 = time.perf_counter()
                answer = net(left.to(device), right.to(device)).float().cpu()
                synchronise(device)
            return (f"{(time.perf_counter() - t0) * 1000:.0f} ms, largest difference "
                    f"{float((answer - reference).abs().max()):.4f} px")


def smoke_run(out: Path, device: str, extra: list[str], launcher: list[str] | None = None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
    command = (launcher or [sys.executable]) + ["-m", "ragstereo.cli", "run", "--preset", "smoke", "--device", device,
                                                "--out", str(out), *extra]
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=900)
    if done.returncode != 0:
        raise RuntimeError(f"exit {done.returncode}: {done.stderr.strip().splitlines()[-1] if done.stderr else ''}")
    return json.loads((out / "results.json").read_text())


def largest_difference(a: dict, b: dict) -> float:
    values = [abs(x - y) for ra, rb in zip(a["epe"], b["epe"]) for x, y in zip(ra, rb) if x == x and y == y]
    return max(values) if values else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", choices=["cuda", "cpu"])
    parser.add_argument("--quick", action="store_true", help="smoke sizes (about a minute on a CPU)")
    parser.add_argument("--out", type=Path, default=None, help="folder for the runs and gpu_check.md (default: a "
                        "temporary folder)")
    args = parser.parse_args()
    device = torch.device(args.device)
    out = args.out or Path(tempfile.mkdtemp(prefix="gpu_check-"))
    out.mkdir(parents=True, exist_ok=True)
    gpus = torch.cuda.device_count() if device.type == "cuda" else 0
    header = (f"gpu_check on {torch.cuda.get_device_name(0) if gpus else 'CPU'} ({gpus} GPU(s) visible), torch "
              f"{torch.__version__}, {'quick' if args.quick else 'full'}")
    print(f"{header}\n\n| step | result | s |\n|---|---|---|", flush=True)
    if args.quick:
        network_steps("paper-scale step", "smoke", device, (48, 96), 2, 1)
        network_steps("cpu-preset step", "smoke", device, (36, 72), 2, 1)
        inference_step("smoke", device, (48, 144))
        run_extra = ["--steps", "1", "--order", "cloudy,foggy"]  # two scenes: one grows on the other
    else:
        paper = get_preset("paper").train
        network_steps("paper-scale step", "paper", device, paper.crop, paper.batch_size, 3)
        cpu = get_preset("cpu").train
        network_steps("cpu-preset step", "cpu", device, cpu.crop, cpu.batch_size, 3)
        inference_step("cpu", device, (384, 1248))
        run_extra = []
    results: dict[str, dict] = {}

    @step(f"smoke continual run on {device.type}")
    def _():
        results["device"] = smoke_run(out / "smoke-device", device.type, run_extra)
        return f"FAE EPE {results['device']['fae']['epe']:.3f} px, BWT {results['device']['bwt']['epe']:+.3f}"

    @step("the same run on the CPU, against it")
    def _():
        results["cpu"] = smoke_run(out / "smoke-cpu", "cpu", run_extra)
        if "device" not in results:
            return "the device run failed; nothing to compare"
        difference = largest_difference(results["device"], results["cpu"])
        if not difference <= TOLERANCE_PX:
            raise AssertionError(f"the error matrices differ by {difference:.4f} px (tolerance {TOLERANCE_PX} px)")
        return f"largest difference of the error matrices {difference:.4f} px (tolerance {TOLERANCE_PX})"

    processes = max(1, gpus)

    @step(f"torchrun --nproc-per-node {processes} (smoke), against one process")
    def _():
        launcher = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(processes)]
        results["torchrun"] = smoke_run(out / "smoke-torchrun", device.type, run_extra, launcher)
        single = results.get("device") or results.get("cpu")
        if single is None:
            return f"FAE EPE {results['torchrun']['fae']['epe']:.3f} px; no single-process run to compare"
        difference = largest_difference(results["torchrun"], single)
        if not difference <= TOLERANCE_PX:
            raise AssertionError(f"the error matrices differ by {difference:.4f} px (tolerance {TOLERANCE_PX} px)")
        return f"FAE EPE {results['torchrun']['fae']['epe']:.3f} px, largest difference {difference:.4f} px"

    @step("ONNX export of the cpu network, onnxruntime against PyTorch")
    def _():
        import onnxruntime as ort

        from ragstereo.inference.export import check_export, export_model

        config = get_preset("smoke" if args.quick else "cpu").net
        torch.manual_seed(0)
        model = OnePath(StereoNet(config).eval())
        providers = [p for p in ("CUDAExecutionProvider", "CPUExecutionProvider") if p in ort.get_available_providers()]
        if device.type == "cpu":
            providers = ["CPUExecutionProvider"]
        export_model(model, out / "onnx", size=(48, 96))
        worst = check_export(model, out / "onnx", [(48, 96)], tuple(providers))
        return f"{providers[0]}: largest difference {max(worst.values()):.5f} px"

    table = "\n".join(f"| {name} | {result} | {seconds} |" for name, result, seconds in ROWS)
    (out / "gpu_check.md").write_text(f"{header}\n\n| step | result | s |\n|---|---|---|\n{table}\n")
    failed = sum(result.startswith("FAILED") for _, result, _ in ROWS)
    print(f"\n{len(ROWS) - failed} of {len(ROWS)} steps passed; table in {out / 'gpu_check.md'}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
