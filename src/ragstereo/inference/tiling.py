"""Running a pair whole or in horizontal strips to fit the memory, and at another scale."""

from __future__ import annotations

import numpy as np
import torch

from ragstereo.inference.model import ContinualModel
from ragstereo.inference.sizing import (MAX_UPSCALE, MIN_SIDE, POLISHED_UPSCALE, PROBE_QUANTILE,  # noqa: F401 (re-exported)
                                        PROBE_SCALE, UPSCALE_PIXELS, available_memory, check_min_size,
                                        finite_answer, probe_scale, probe_step, scale_for, scaled_size)
from ragstereo.nn.network import NetConfig, inference_bytes


# Rows each strip reads beyond the rows it answers for, above and below. The Matching Net's 1/12 level
# sees far: on a 480 x 96 pair a BN-calibrated smoke network in strips of 48 rows is off by 0.44 px on
# average with 48 rows of overlap, 0.011 px with 96, and at most 0.001 px with 144.
STRIP_OVERLAP = 144


def plan_strips(config: NetConfig, height: int, width: int, max_pixels: int | None = None,
                rows: int | None = None, memory: int | None = None) -> int | None:
    """How to run a ``height`` x ``width`` pair: None (whole), or the rows per horizontal strip.

    ``rows`` forces strips; otherwise a pair that this machine's memory (``memory`` bytes, default
    MemAvailable) cannot hold whole runs in the tallest strips (multiples of the stride) that it
    can. Strips span the whole width, so the disparity search along each row is never cut; each
    reads :data:`STRIP_OVERLAP` more rows above and below than it answers for. Refuses a pair over
    ``max_pixels`` and one whose narrowest strip does not fit either.
    """
    if max_pixels is not None and height * width > max_pixels:
        raise ValueError(f"a {width} x {height} pair has more than --max-pixels {max_pixels} pixels; resize it")
    if rows is not None:
        return rows if rows < height else None
    have = available_memory() if memory is None else memory
    if have is None or inference_bytes(config, height, width) <= have:
        return None
    stride = config.stride
    fits = [r for r in range(stride, height, stride) if inference_bytes(config, r + 2 * STRIP_OVERLAP, width) <= have]
    if not fits:
        need = inference_bytes(config, stride + 2 * STRIP_OVERLAP, width)
        raise ValueError(f"a {width} x {height} pair needs about {need / 1e9:.1f} GB with this model even in strips "
                         f"of {stride} rows, and {have / 1e9:.1f} GB are available; resize it")
    return fits[-1]


def check_size(config, height: int, width: int, max_pixels: int | None) -> None:
    """Refuse a pair that cannot run whole (``stream`` runs every frame whole): one under ``MIN_SIDE``,
    one over ``max_pixels``, or one that :func:`plan_strips` would split for this machine's memory."""
    check_min_size(height, width)
    if plan_strips(config, height, width, max_pixels) is not None:
        need, have = inference_bytes(config, height, width), available_memory()
        raise ValueError(f"a {width} x {height} pair needs about {need / 1e9:.1f} GB with this model and "
                         f"{have / 1e9:.1f} GB are available; resize it (or crop it; predict runs it in strips)")


def forward_in_strips(model: ContinualModel, left: torch.Tensor, right: torch.Tensor, rows: int,
                      overlap: int = STRIP_OVERLAP) -> torch.Tensor:
    """The disparity (1, H, W) of one pair, run in horizontal strips of ``rows`` rows (see
    :func:`plan_strips`). A routing model routes the whole left image once and runs that path in
    every strip (``model.last_route`` holds the routing)."""
    if left.shape[0] != 1:
        raise ValueError("strips are for one pair at a time")
    scene = None
    if model.routed:
        model.last_route = model.route(left)
        scene = int(model.last_route.scene[0])
    height = left.shape[2]
    out = None
    for top in range(0, height, rows):
        bottom = min(top + rows, height)
        a, b = max(0, top - overlap), min(height, bottom + overlap)
        disp = model(left[:, :, a:b], right[:, :, a:b], scene)
        out = disp.new_empty((1, height, disp.shape[2])) if out is None else out
        out[:, top:bottom] = disp[:, top - a:bottom - a]
    return out


def rescaled(predict, scale: float, disparity: bool = True):
    """A predictor that runs ``predict`` on the pair resized by ``scale`` (bilinear, antialiased when
    shrinking) and answers at the input size: the answer upsampled bilinearly and, for disparities,
    multiplied by the ratio of the widths, so a network of maxdisp D answers up to about D / scale
    px (a depth network's metres are not multiplied). ``scale`` 1 returns ``predict`` itself."""
    if not scale > 0:
        raise ValueError(f"the scale must be above 0, got {scale}")
    if scale == 1:
        return predict
    import torch.nn.functional as F

    def run(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        height, width = left.shape[-2:]
        size = scaled_size(height, width, scale)
        small = [F.interpolate(x.float(), size=size, mode="bilinear", align_corners=False, antialias=scale < 1)
                 for x in (left, right)]
        answer = predict(*small).float()
        full = F.interpolate(answer[:, None], size=(height, width), mode="bilinear", align_corners=False)[:, 0]
        return full * (width / size[1]) if disparity else full

    return run


def choose_scale(predict, left: torch.Tensor, right: torch.Tensor, maxdisp: int,
                 most: float = MAX_UPSCALE) -> tuple[float, float | None]:
    """The scale to run ``predict`` (a network answering up to ``maxdisp`` px) at on this pair, and the
    coarse estimate of its disparity range (the :data:`PROBE_QUANTILE` quantile, px at the input size;
    None where the pair is too small to probe). A pass at :data:`PROBE_SCALE` (larger for a small pair, up to
    1) estimates the range, and the pair runs at the scale that brings the estimate to ``FILL * maxdisp``:
    smaller where the range exceeds that, larger where it falls short (at most ``most``, and at
    most :data:`UPSCALE_PIXELS` pixels). Enlarging spreads the disparities over more of the network's levels:
    its error is about the same in its own pixels at every scale (the shipped base on Motorcycle at quarter
    size: 1.87 px at scale 1, 0.93 px at 2.2), so in the input's pixels it shrinks by the scale."""
    height, width = left.shape[-2:]
    probe = probe_scale(height, width, maxdisp)
    if probe is None:
        return 1.0, None
    with torch.inference_mode():
        coarse = rescaled(predict, probe)(left, right).float()
    estimate = float(torch.quantile(coarse.flatten()[:: probe_step(coarse.numel())], PROBE_QUANTILE))
    return scale_for(estimate, height, width, maxdisp, probe, most), estimate


def polished(predict, settings):
    """A predictor whose answers are ``predict``'s polished (:func:`ragstereo.inference.polish.polish` with
    ``settings``) at the pair's size, pair by pair, as ``ragstereo predict`` answers by default."""
    from ragstereo.inference.polish import polish

    def run(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        answer = predict(left, right).float()
        views = [x.float().permute(0, 2, 3, 1).cpu().numpy() for x in (left, right)]
        out = [polish(views[0][b], views[1][b], answer[b].cpu().numpy(), settings) for b in range(answer.shape[0])]
        return torch.from_numpy(np.stack(out)).to(answer.device)

    return run


def auto_scaled(predict, maxdisp: int, most: float = MAX_UPSCALE):
    """A predictor that runs ``predict`` at the scale :func:`choose_scale` picks for each pair (one pair
    per call; enlarging at most ``most``), as ``ragstereo predict`` does without ``--scale``; ``run.scales``
    lists the scales used."""
    def run(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        if left.shape[0] != 1:
            raise ValueError("the scale is chosen per pair: one pair at a time")
        scale, _ = choose_scale(predict, left, right, maxdisp, most)
        run.scales.append(scale)
        return rescaled(predict, scale)(left, right)

    run.scales = []
    return run
