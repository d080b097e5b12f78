"""onnxruntime against PyTorch on this machine: one exported path of the given preset's base
network, batch-1 inference at --size, and the largest disparity difference between the two.

    python benchmarks/bench_onnx.py [--preset cpu] [--size 120x264] [--repeats 10]

Needs the extra ragstereo[onnx]. The graph is traced at the size itself (a multiple of the stride).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from bench_network import _median_time  # this folder is on sys.path when the script runs


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--size", default="120x264")
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    import onnxruntime as ort
    import torch

    from ragstereo.inference.export import export_path
    from ragstereo.inference.model import OnePath
    from ragstereo.nn.network import StereoNet
    from ragstereo.continual.presets import get_preset

    h, w = (int(v) for v in args.size.lower().split("x"))
    torch.manual_seed(0)
    model = OnePath(StereoNet(get_preset(args.preset).net)).eval()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        file = export_path(model, 0, Path(tmp) / "path.onnx", (h, w))
        export_s = time.perf_counter() - start
        options = ort.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        session = ort.InferenceSession(str(file), options, providers=["CPUExecutionProvider"])
        left, right = torch.rand(2, 1, 3, h, w)
        feed = {"left": left.numpy(), "right": right.numpy()}
        with torch.inference_mode():
            want = model(left, right).numpy()
            torch_s = _median_time(lambda: model(left, right), args.repeats)
        got = session.run(None, feed)[0]
        ort_s = _median_time(lambda: session.run(None, feed), args.repeats)
    print(f"{args.preset} base network, batch 1 at {h} x {w}, {torch.get_num_threads()} threads, torch "
          f"{torch.__version__}, onnxruntime {ort.__version__}")
    print(f"export {export_s:.1f} s; PyTorch {1000 * torch_s:.1f} ms, onnxruntime {1000 * ort_s:.1f} ms "
          f"({torch_s / ort_s:.2f}x); largest disparity difference {abs(got - want).max():.2e} px")


if __name__ == "__main__":
    main()
