"""The size a pair runs at (its scale, and whether the memory holds it whole), and bilinear resizing, in
NumPy alone.

``predict`` runs the network on a pair resized so that its disparities fit the network's range
(:func:`ragstereo.inference.tiling.choose_scale` in PyTorch, :mod:`ragstereo.inference.onnx_predict`
without it). Both take the rule from here, so the two engines choose the same scale for the same
coarse answer. :func:`resize` computes what ``torch.nn.functional.interpolate`` computes in bilinear
mode with ``align_corners=False`` (antialiased or not): the same weights, applied as two matrix
products, so a pair resized here and there differs by float32 rounding only (a test holds it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Prediction:
    """What one prediction ran (:meth:`ragstereo.inference.api.Model.predict`, or on onnxruntime): the
    network's input size, the strips (None: whole), seconds (the polish's included), the scale, and where
    the scale was chosen, the coarse estimate of the largest disparity; whether the answer was polished."""

    size: tuple[int, int]
    strip_rows: int | None
    seconds: float
    scale: float = 1.0
    estimate: float | None = None
    chosen: bool = False
    polished: bool = False


PROBE_SCALE = 0.25     # the coarse pass that estimates a pair's disparity range runs at this scale (or larger, below)
PROBE_QUANTILE = 0.95   # its estimate: this quantile of the coarse answer (0.995 caught a 3 % patch the
                       # quarter-size pass had answered at its ceiling, 125 px, on Motorcycle at full size, true 60)
PROBE_MIN_SIDE = 48    # the probe runs at the smallest scale from PROBE_SCALE up that gives it this many rows and columns
PROBE_SAMPLES = 100_000  # the quantile is taken over every k-th pixel of the coarse answer, k giving about this many
FILL = 0.85            # the chosen scale puts the estimate at this share of the network's range
MAX_UPSCALE = 2.5      # a pair whose disparities fill less of the range is enlarged, at most this much,
POLISHED_UPSCALE = 1.5  # or this much where the answer is polished: benchmarks/bench_upscale.py ranks the polished
                        # answer's error on held-out synthetic pairs lowest there (docs/results.md, "Enlarging less")
UPSCALE_PIXELS = 200_000  # and never past this many pixels (about 1 s of the shipped base on 2 cores)


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where there is no such file)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def finite_answer(answer: np.ndarray, suspect: str | None = None) -> np.ndarray:
    """``answer`` where every value is finite; else a ValueError (``suspect`` names the likely cause)."""
    if not np.isfinite(answer).all():
        hint = f" (the {suspect.replace('_', '-')} too large?)" if suspect else ""
        raise ValueError(f"the network answered NaN or infinite values on {int((~np.isfinite(answer)).sum())} "
                         f"pixels{hint}; nothing is written")
    return answer


MIN_SIDE = 16  # px: below it the cost volume has no room for a disparity, and every answer is made up


def check_min_size(height: int, width: int) -> None:
    """Refuse a pair too small to match (either side under ``MIN_SIDE`` px)."""
    if min(height, width) < MIN_SIDE:
        raise ValueError(f"a {width} x {height} pair is too small to match: both sides need at least {MIN_SIDE} px")


def scaled_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """The size a ``height`` x ``width`` pair runs at when resized by ``scale`` (at least 1 x 1)."""
    return max(1, round(height * scale)), max(1, round(width * scale))


def probe_scale(height: int, width: int, maxdisp: int) -> float | None:
    """The scale of the coarse pass over a ``height`` x ``width`` pair (None: too small to probe)."""
    probe = max(PROBE_SCALE, PROBE_MIN_SIDE / min(height, width))
    return None if probe > 1 or width <= maxdisp else probe


def probe_step(pixels: int) -> int:
    """Every how many pixels of a coarse answer of ``pixels`` pixels the estimate's quantile reads."""
    return max(1, pixels // PROBE_SAMPLES)


def scale_for(estimate: float, height: int, width: int, maxdisp: int, probe: float, most: float = MAX_UPSCALE) -> float:
    """The scale that brings the estimated largest disparity ``estimate`` (px at the input size) to
    ``FILL * maxdisp``: never below the probe's own scale, and when enlarging at most ``most``
    (:data:`MAX_UPSCALE`; :data:`POLISHED_UPSCALE` for a polished answer, :func:`upscale_limit`) and
    :data:`UPSCALE_PIXELS` pixels."""
    fill = FILL * maxdisp / max(estimate, 1e-3)
    if fill < 1:
        return max(probe, fill)
    return min(fill, largest_scale(height, width, most))


def largest_scale(height: int, width: int, most: float = MAX_UPSCALE) -> float:
    """The most :func:`scale_for` enlarges a ``height`` x ``width`` pair: ``most``, and
    :data:`UPSCALE_PIXELS` pixels, never below 1."""
    return max(1.0, min(most, (UPSCALE_PIXELS / (height * width)) ** 0.5))


def upscale_limit(polished: bool) -> float:
    """How much :func:`scale_for` may enlarge a pair whose answer is (or is not) polished."""
    return POLISHED_UPSCALE if polished else MAX_UPSCALE


def image_array(image: np.ndarray) -> np.ndarray:
    """An (H, W, 3) image (uint8, or floats in [0, 1]) as the network reads it: float32 (3, H, W) in [0, 1]."""
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"an image is (H, W, 3), got shape {array.shape}")
    array = array.astype(np.float32) / 255.0 if array.dtype == np.uint8 else array.astype(np.float32)
    return np.ascontiguousarray(array.transpose(2, 0, 1))


def _weights(size_in: int, size_out: int, antialias: bool) -> np.ndarray:
    """The (size_out, size_in) matrix of PyTorch's bilinear interpolation along one axis: a triangle
    filter centred on each output pixel's source position, widened by the shrink factor when
    antialiasing, its weights normalised over the pixels inside the image (the edge is clamped)."""
    ratio = size_in / size_out
    support = ratio if antialias and ratio > 1 else 1.0
    centre = ratio * (np.arange(size_out, dtype=np.float64) + 0.5)
    lo = np.maximum((centre - support + 0.5).astype(np.int64), 0)
    hi = np.minimum((centre + support + 0.5).astype(np.int64), size_in)
    x = np.arange(size_in, dtype=np.float64)
    w = np.clip(1.0 - np.abs((x[None, :] - centre[:, None] + 0.5) / support), 0.0, None)
    w *= (x[None, :] >= lo[:, None]) & (x[None, :] < hi[:, None])
    return (w / w.sum(1, keepdims=True)).astype(np.float32)


def resize(array: np.ndarray, size: tuple[int, int], antialias: bool = False) -> np.ndarray:
    """``array`` (..., H, W) float32 resized bilinearly to ``size`` (rows, columns), as PyTorch's
    ``interpolate(mode="bilinear", align_corners=False, antialias=antialias)`` does."""
    height, width = array.shape[-2:]
    if (height, width) == tuple(size):
        return array.astype(np.float32, copy=False)
    rows, cols = _weights(height, size[0], antialias), _weights(width, size[1], antialias)
    return np.matmul(np.matmul(rows, array.astype(np.float32, copy=False)), cols.T)
