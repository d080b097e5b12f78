"""Stereo and continual-learning metrics, as pure functions.

Per-pixel error e = d_pred - d_true over valid pixels only (``valid`` true and d_true > 0).

Image-level metrics take tensors or arrays of shape (H, W) or (B, H, W) and average *per image,
then over images* (the paper's protocol, ``reduction="image"``); ``reduction="pooled"`` averages
over all valid pixels of the batch at once. Images with no valid pixel are skipped in the
per-image mean (and the result is NaN if no image has one).

Result-matrix metrics take ``E[i][j]``: the error on scene j after learning scene i (a float
NaN above the diagonal, where j > i). These are *errors*, so lower is better and a positive
backward transfer means forgetting.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch

from ragstereo.tasks.task import DEPTH

Array = torch.Tensor | np.ndarray


def _as_batch(pred: Array, target: Array, valid: Array | None):
    pred_t = torch.as_tensor(pred, dtype=torch.float64)
    target_t = torch.as_tensor(target, dtype=torch.float64)
    if pred_t.shape != target_t.shape:
        raise ValueError(f"prediction {tuple(pred_t.shape)} and target {tuple(target_t.shape)} differ")
    mask = target_t > 0
    if valid is not None:
        mask = mask & torch.as_tensor(valid, dtype=torch.bool)
    if pred_t.dim() == 2:
        pred_t, target_t, mask = pred_t[None], target_t[None], mask[None]
    if pred_t.dim() != 3:
        raise ValueError(f"expected (H, W) or (B, H, W), got {tuple(pred_t.shape)}")
    return pred_t, target_t, mask


def _reduce(per_pixel: torch.Tensor, mask: torch.Tensor, reduction: str) -> float:
    if reduction == "pooled":
        n = mask.sum()
        return float((per_pixel * mask).sum() / n) if n > 0 else math.nan
    if reduction != "image":
        raise ValueError(f"reduction must be 'image' or 'pooled', got {reduction!r}")
    counts = mask.flatten(1).sum(1)
    sums = (per_pixel * mask).flatten(1).sum(1)
    has = counts > 0
    if not has.any():
        return math.nan
    return float((sums[has] / counts[has]).mean())


def epe(pred: Array, target: Array, valid: Array | None = None, reduction: str = "image") -> float:
    """End-point error: mean |d_pred - d_true| over valid pixels, in pixels."""
    p, t, m = _as_batch(pred, target, valid)
    return _reduce((p - t).abs(), m, reduction)


def bad_n(pred: Array, target: Array, valid: Array | None = None, n: float = 3.0,
          reduction: str = "image") -> float:
    """Share (in [0, 1]) of valid pixels with |d_pred - d_true| > n px."""
    p, t, m = _as_batch(pred, target, valid)
    return _reduce(((p - t).abs() > n).double(), m, reduction)


def d1_all(pred: Array, target: Array, valid: Array | None = None, reduction: str = "image") -> float:
    """KITTI D1-all: share (in [0, 1]) of valid pixels with |e| > 3 px and |e| > 5 % of d_true."""
    p, t, m = _as_batch(pred, target, valid)
    err = (p - t).abs()
    outlier = (err > 3.0) & (err > 0.05 * t)
    return _reduce(outlier.double(), m, reduction)


def rms(pred: Array, target: Array, valid: Array | None = None, reduction: str = "image") -> float:
    """Root-mean-square disparity error over valid pixels (per image, then averaged; or pooled)."""
    p, t, m = _as_batch(pred, target, valid)
    if reduction == "pooled":
        mean_sq = _reduce((p - t) ** 2, m, "pooled")
        return math.sqrt(mean_sq) if not math.isnan(mean_sq) else math.nan
    per_image = [math.sqrt(float(((p[i] - t[i]) ** 2)[m[i]].mean())) for i in range(p.shape[0]) if m[i].any()]
    return float(np.mean(per_image)) if per_image else math.nan


def error_quantile(pred: Array, target: Array, valid: Array | None = None, q: float = 0.9,
                   reduction: str = "image") -> float:
    """The ``q`` quantile of |d_pred - d_true| over valid pixels (Middlebury's A90 is q = 0.9)."""
    p, t, m = _as_batch(pred, target, valid)
    err = (p - t).abs()
    if reduction == "pooled":
        return float(torch.quantile(err[m], q)) if m.any() else math.nan
    per_image = [float(torch.quantile(err[i][m[i]], q)) for i in range(p.shape[0]) if m[i].any()]
    return float(np.mean(per_image)) if per_image else math.nan


def depth_metrics(pred: Array, target: Array, valid: Array | None = None, min_depth: float = 1e-3,
                  max_depth: float = 80.0) -> dict[str, float]:
    """The monocular depth metrics (Eigen et al.; NewCRFs reports them): RMSE (m), REL (mean
    |p - t| / t), log10 (mean |log10 p - log10 t|) and the shares of pixels with
    max(p / t, t / p) < 1.25, 1.25^2, 1.25^3, over pixels whose true depth lies in
    (``min_depth``, ``max_depth``) (the usual 80 m cap of driving data), predictions clamped to the
    same range; each per image, then averaged over the images."""
    p, t, m = _as_batch(pred, target, valid)
    m = m & (t > min_depth) & (t < max_depth)
    p = p.clamp(min_depth, max_depth)
    ratio = torch.maximum(p / t.clamp_min(min_depth), t / p)
    out = {"rmse": [], "rel": [], "log10": [], "delta1": [], "delta2": [], "delta3": []}
    for i in range(p.shape[0]):
        if not m[i].any():
            continue
        pi, ti, ri = p[i][m[i]], t[i][m[i]], ratio[i][m[i]]
        out["rmse"].append(float(((pi - ti) ** 2).mean().sqrt()))
        out["rel"].append(float(((pi - ti).abs() / ti).mean()))
        out["log10"].append(float((torch.log10(pi) - torch.log10(ti)).abs().mean()))
        for k in (1, 2, 3):
            out[f"delta{k}"].append(float((ri < 1.25 ** k).double().mean()))
    return {k: float(np.mean(v)) if v else math.nan for k, v in out.items()}


def benchmark_metrics(pred: Array, target: Array, valid: Array | None = None, noc: Array | None = None,
                      reduction: str = "image") -> dict[str, float]:
    """What KITTI and Middlebury report: EPE, D1-all, bad-0.5/1/2/3/4, RMS, A90, A95, on all valid
    pixels and, with ``noc`` (the non-occluded mask of the ground truth), on the non-occluded
    ones too (keys ``<metric>_noc``)."""
    def on(mask) -> dict[str, float]:
        out = {"epe": epe(pred, target, mask, reduction), "d1": d1_all(pred, target, mask, reduction),
               "rms": rms(pred, target, mask, reduction), "a90": error_quantile(pred, target, mask, 0.9, reduction),
               "a95": error_quantile(pred, target, mask, 0.95, reduction)}
        for n in (0.5, 1, 2, 3, 4):
            out[f"bad{n:g}"] = bad_n(pred, target, mask, float(n), reduction)
        return out

    result = on(valid)
    if noc is not None:
        both = torch.as_tensor(noc, dtype=torch.bool) & (torch.as_tensor(valid, dtype=torch.bool)
                                                          if valid is not None else True)
        result.update({f"{k}_noc": v for k, v in on(both).items()})
    return result


class StereoMeter:
    """Accumulates per-image EPE and D1 over batches (the paper's per-image protocol)."""

    def __init__(self) -> None:
        self.epe: list[float] = []
        self.d1: list[float] = []

    def update(self, pred: Array, target: Array, valid: Array | None = None) -> None:
        p, t, m = _as_batch(pred, target, valid)
        for i in range(p.shape[0]):
            if m[i].any():
                self.epe.append(epe(p[i], t[i], m[i]))
                self.d1.append(d1_all(p[i], t[i], m[i]))

    def gathered(self) -> "StereoMeter":
        """A meter holding every rank's images (itself when not distributed)."""
        from ragstereo.core import distributed

        if not distributed.is_distributed():
            return self
        meter = StereoMeter()
        meter.epe, meter.d1 = distributed.gather_lists(self.epe), distributed.gather_lists(self.d1)
        return meter

    def result(self) -> dict[str, float]:
        if not self.epe:
            return {"epe": math.nan, "d1": math.nan, "images": 0}
        return {"epe": float(np.mean(self.epe)), "d1": float(np.mean(self.d1)), "images": len(self.epe)}


class BandMeter:
    """Error by true disparity: per band ``[edges[k], edges[k + 1])`` (px), pooled over every valid pixel
    of every image, the share of pixels in it, the EPE and the bias (mean signed error, + too near)."""

    def __init__(self, edges: Sequence[float]) -> None:
        self.edges = [float(e) for e in edges]
        if len(self.edges) < 2 or any(b <= a for a, b in zip(self.edges, self.edges[1:])) or self.edges[0] < 0:
            raise ValueError(f"band edges must be at least two rising disparities from 0 up, got {list(edges)}")
        bands = len(self.edges) - 1
        self.count, self.abs, self.signed = np.zeros(bands), np.zeros(bands), np.zeros(bands)

    def update(self, pred: Array, target: Array, valid: Array | None = None) -> None:
        p, t, m = _as_batch(pred, target, valid)
        p, t = p[m].numpy(), t[m].numpy()
        band = np.searchsorted(self.edges, t, side="right") - 1
        inside = (band >= 0) & (band < len(self.count))
        error = p[inside] - t[inside]
        np.add.at(self.count, band[inside], 1)
        np.add.at(self.abs, band[inside], np.abs(error))
        np.add.at(self.signed, band[inside], error)

    def result(self) -> list[dict[str, float]]:
        total = max(self.count.sum(), 1)
        return [{"low": lo, "high": hi, "share": n / total, "epe": a / n if n else math.nan,
                 "bias": b / n if n else math.nan}
                for lo, hi, n, a, b in zip(self.edges, self.edges[1:], self.count, self.abs, self.signed)]


class DepthMeter:
    """Accumulates :func:`depth_metrics` per image over batches (depth in metres).

    Its result also holds ``epe`` and ``d1``, the error and the share of bad pixels that the runner's
    matrices, the searches' scores and the reports read for any task: for depth RMSE (m) and
    1 - delta1 (the share of pixels off by a factor 1.25 or more).
    """

    KEYS = DEPTH.scores  # rmse, rel, log10, delta1, delta2, delta3

    def __init__(self, max_depth: float = 80.0) -> None:
        self.max_depth = max_depth
        self.rows: list[dict[str, float]] = []

    def update(self, pred: Array, target: Array, valid: Array | None = None) -> None:
        p, t, m = _as_batch(pred, target, valid)
        for i in range(p.shape[0]):
            row = depth_metrics(p[i:i + 1], t[i:i + 1], m[i:i + 1], max_depth=self.max_depth)
            if not math.isnan(row["rmse"]):
                self.rows.append(row)

    def gathered(self) -> "DepthMeter":
        from ragstereo.core import distributed

        if not distributed.is_distributed():
            return self
        meter = DepthMeter(self.max_depth)
        meter.rows = distributed.gather_lists(self.rows)
        return meter

    def result(self) -> dict[str, float]:
        if not self.rows:
            return {"epe": math.nan, "d1": math.nan, **{k: math.nan for k in self.KEYS}, "images": 0}
        out = {k: float(np.mean([r[k] for r in self.rows])) for k in self.KEYS}
        return {"epe": out["rmse"], "d1": 1.0 - out["delta1"], **out, "images": len(self.rows)}


# ----------------------------------------------------------------------------------------------
# Result-matrix metrics


def _matrix(errors: Sequence[Sequence[float]]) -> np.ndarray:
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 2 or e.shape[0] != e.shape[1] or e.shape[0] == 0:
        raise ValueError(f"expected a square N x N result matrix, got shape {e.shape}")
    return e


def final_average_error(errors: Sequence[Sequence[float]]) -> float:
    """FAE = (1/N) sum_j E[N][j]: mean error of the final model over all N scenes."""
    e = _matrix(errors)
    return float(np.mean(e[-1]))


def backward_transfer(errors: Sequence[Sequence[float]]) -> float:
    """BWT = (1/(N-1)) sum_{j<N} (E[N][j] - E[j][j]). Positive = forgetting (errors grew).

    Defined as 0.0 for a single scene (nothing to forget).
    """
    e = _matrix(errors)
    n = e.shape[0]
    if n == 1:
        return 0.0
    return float(np.mean([e[-1, j] - e[j, j] for j in range(n - 1)]))


def average_reuse_rate(reused_params: Sequence[int], path_params: Sequence[int]) -> float:
    """ARR = mean over scenes 2..N of reused_params[i] / path_params[i].

    ``reused_params[i]`` is the number of parameters of scene i's path that belong to units
    learned on earlier scenes; ``path_params[i]`` the parameters of the whole path. The first
    scene reuses nothing by definition and is excluded; a single scene gives 0.0.
    """
    if len(reused_params) != len(path_params):
        raise ValueError("reused_params and path_params must have one entry per scene")
    if len(path_params) < 2:
        return 0.0
    rates = [r / p for r, p in zip(reused_params[1:], path_params[1:])]
    return float(np.mean(rates))
