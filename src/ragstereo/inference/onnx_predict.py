"""``predict`` without PyTorch: a model's exported path on onnxruntime.

Importing PyTorch takes about 2 s on 2 CPU cores, longer than the shipped base needs to answer a
KITTI-sized frame at the scale ``predict`` chooses; onnxruntime imports in about 0.2 s. So a model
folder that holds an ONNX export of its one path, made from its current weights (``MODEL/onnx/``,
as ``ragstereo export --model MODEL --out MODEL/onnx`` writes it; the shipped base has one), answers
``predict`` there when nothing asked for needs PyTorch (:func:`why_not`). It computes what
:meth:`ragstereo.inference.api.Model.predict` computes: the same scale rule and resizing
(:mod:`ragstereo.inference.sizing`), the same replicate padding to the stride, the same graph, so the
two answers differ by float rounding (a test holds them within 1e-3 px).
"""

from __future__ import annotations

import importlib.util
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragstereo.core.checkpoint import read_manifest
from ragstereo.inference.polish import PolishSettings, polish as polish_disparity, polish_settings
from ragstereo.inference.sizing import (PROBE_QUANTILE, Prediction, available_memory, check_min_size, finite_answer,
                                        image_array, largest_scale, probe_scale, probe_step, resize, scale_for,
                                        scaled_size, upscale_limit)

GRAPHS = "onnx"  # the export's folder inside a model folder
# Above this many pixels at the size the network runs, PyTorch's quicker forward pass outweighs its slower
# start: on 2 cores of an AMD EPYC the shipped base's export took 1.5-2.2 us a pixel more than PyTorch at
# 384 x 1248 (2.03-2.56 against 1.31-1.49 s) and started 1.1-1.2 s sooner, so the two break even at about
# 550-700 k pixels by two runs' figures (docs/results.md, "predict on onnxruntime"); a KITTI frame (384 x 1248
# padded, 479 k pixels) still answers sooner on onnxruntime.
ONNX_MAX_PIXELS = 500_000


@dataclass(frozen=True)
class Graph:
    """An export that serves ``predict`` for a model: its graph file, stride, range and memory per pixel."""

    file: Path
    stride: int
    maxdisp: int
    bytes_per_pixel: float  # of a forward pass, per pixel of the padded input (the stereo task's is linear)


def exported_graph(folder: Path) -> tuple[Graph | None, str]:
    """The export of the model in ``folder`` that ``predict`` can run on onnxruntime, and an empty
    string; or None and why not (in words, for an error message)."""
    model = read_manifest(folder)
    path = folder / GRAPHS / "manifest.json"
    if not path.is_file():
        return None, (f"{folder} holds no ONNX export (write one with: ragstereo export --model {folder} "
                      f"--out {folder / GRAPHS})")
    try:
        export = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        return None, f"{path}: corrupt manifest ({exc})"
    config = model.get("model", {}).get("config", {})
    if export.get("format") != "ragstereo-onnx" or not isinstance(export.get("paths"), dict):
        return None, f"{path} is not an ONNX export's manifest"
    if export.get("weights") is None or export.get("weights") != model.get("weights"):
        return None, f"the ONNX export in {folder / GRAPHS} was made from other weights than the model's (export again)"
    if export.get("routing") != "one path" or len(export["paths"]) != 1:
        return None, "the model routes between paths; onnxruntime runs a one-path model"
    if config.get("task", "stereo") != "stereo" or "bytes_per_pixel" not in export:
        return None, "onnxruntime runs a stereo model's export (made by this version of ragstereo)"
    file = folder / GRAPHS / next(iter(export["paths"].values()))
    if not file.is_file() or "/" in file.name:
        return None, f"the ONNX export in {folder / GRAPHS} lacks its graph {file.name}"
    return Graph(file, int(export["stride"]), int(export["maxdisp"]), float(export["bytes_per_pixel"])), ""


def why_not(options: dict, graph: Graph | None, reason: str, height: int, width: int, quickest: bool = True) -> str:
    """Why ``predict`` does not run a ``height`` x ``width`` pair on onnxruntime (empty: it can).
    ``options`` are predict's (refine, bf16, strip_rows, scene, device, scale), ``graph`` and ``reason``
    what :func:`exported_graph` found; ``quickest``: also where PyTorch would answer sooner (above
    :data:`ONNX_MAX_PIXELS`)."""
    needs_torch = [name for name in ("refine", "bf16", "strip_rows", "scene") if options.get(name)]
    if needs_torch:
        return f"--{needs_torch[0].replace('_', '-')} runs on PyTorch"
    gpu = Path("/proc/driver/nvidia/version").exists()
    if options.get("device") == "cuda" or (options.get("device", "auto") == "auto" and gpu):
        return "a GPU runs on PyTorch"
    if importlib.util.find_spec("onnxruntime") is None:
        return "onnxruntime is not installed (pip install onnxruntime)"
    if graph is None:
        return reason
    largest = options.get("scale") or largest_scale(height, width)
    rows, cols = (-(-n // graph.stride) * graph.stride for n in scaled_size(height, width, largest))
    if quickest and rows * cols > ONNX_MAX_PIXELS:
        return f"the network may run at {cols} x {rows}, where PyTorch's forward pass is the quicker"
    have = available_memory()
    if have is not None and rows * cols * graph.bytes_per_pixel > have:
        return "the pair needs more memory than is free whole, and PyTorch runs it in strips"
    return ""


class OnnxStereo:
    """A one-path stereo model's export on onnxruntime, answering as :meth:`Model.predict` does."""

    def __init__(self, graph: Graph):
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.log_severity_level = 3  # errors only
        # idle threads sleep instead of spinning: the NumPy between and after the runs (the resize, the polish)
        # then has the cores to itself (a half-size Motorcycle pair: 0.61-0.67 s against 0.83-0.88 s a predict)
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.graph = graph
        self.session = ort.InferenceSession(str(graph.file), options, providers=["CPUExecutionProvider"])
        self.last: Prediction | None = None

    def _forward(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The disparity (H, W) of one (3, H, W) pair: padded by replication to the stride, then cropped."""
        height, width = left.shape[1:]
        pad = ((0, 0), (0, -height % self.graph.stride), (0, -width % self.graph.stride))
        left, right = (np.pad(x, pad, mode="edge")[None] for x in (left, right))
        return self.session.run(None, {"left": left, "right": right})[0][0, :height, :width]

    def _rescaled(self, left: np.ndarray, right: np.ndarray, scale: float) -> np.ndarray:
        """The disparity at the input size of the pair run at ``scale`` (as ``tiling.rescaled``)."""
        if scale == 1:
            return self._forward(left, right)
        height, width = left.shape[1:]
        size = scaled_size(height, width, scale)
        answer = self._forward(*(resize(x, size, antialias=scale < 1) for x in (left, right)))
        return resize(answer, (height, width)) * np.float32(width / size[1])

    def predict(self, left, right, scale: float | None = None, max_pixels: int | None = None,
                polish: "bool | PolishSettings" = True) -> np.ndarray:
        """The disparity (H, W) in px of the pair; ``scale`` and ``polish`` as :meth:`Model.predict`'s."""
        settings = polish_settings(polish)
        pair = image_array(left), image_array(right)
        if pair[0].shape != pair[1].shape:
            raise ValueError(f"left {pair[0].shape[1:]} and right {pair[1].shape[1:]} differ in size")
        height, width = pair[0].shape[1:]
        check_min_size(height, width)
        if scale is not None and not 0 < scale <= 16:
            raise ValueError(f"the scale must be above 0 and at most 16, got {scale}")
        chosen, estimate = scale is None, None
        if chosen:
            scale = 1.0
            probe = probe_scale(height, width, self.graph.maxdisp)
            if probe is not None:
                coarse = self._rescaled(*pair, probe).ravel()
                estimate = float(np.quantile(coarse[:: probe_step(coarse.size)], PROBE_QUANTILE))
                scale = scale_for(estimate, height, width, self.graph.maxdisp, probe, upscale_limit(settings is not None))
        size = scaled_size(height, width, scale)
        if max_pixels is not None and size[0] * size[1] > max_pixels:
            raise ValueError(f"a {size[1]} x {size[0]} pair has more than --max-pixels {max_pixels} pixels; resize it")
        if min(size) < 2 * self.graph.stride:
            raise ValueError(f"the pair runs at {size[1]} x {size[0]}, under the export's least size of "
                             f"{2 * self.graph.stride} px a side; --engine torch runs it")
        start = time.perf_counter()
        disp = finite_answer(self._rescaled(*pair, scale))
        if settings is not None:
            disp = polish_disparity(*(x.transpose(1, 2, 0) for x in pair), disp, settings)
        self.last = Prediction(size, None, time.perf_counter() - start, scale, estimate, chosen, settings is not None)
        return np.clip(disp, 0.0, None)
