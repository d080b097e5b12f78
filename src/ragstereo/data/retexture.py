"""Random-dot re-texturing of a labelled pair: the same geometry, no monocular cue left.

A network pretrained on rendered scenes can learn where things usually are (a far wall at the top,
a floor at the bottom) instead of matching; ``benchmarks/bench_matching.py`` shows the shipped base
network answering random-dot pairs 6-11 px off where SGBM is exact. :func:`retexture` keeps a
pair's left-view disparities and replaces both images by noise that only matching can explain:
the left view is a random texture, the right view the same texture moved by the disparities of
what the right camera sees (:func:`right_view_disparity`), and what the left view does not see
(occlusions, the strip beyond the left border) is independent noise.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ragstereo.tasks.losses import warp_right_to_left

SIGMAS = (0.0, 0.7, 1.5, 3.0)  # Gaussian blur of the noise, px: per-pixel dots to blobs
SAME_SURFACE = 1.0             # neighbours whose disparities differ less than this (px) lie on one surface


def random_texture(height: int, width: int, sigma: float, generator: torch.Generator) -> torch.Tensor:
    """(3, H, W) uniform noise blurred by a Gaussian of ``sigma`` px (0: none), each channel
    stretched back to [0, 1]."""
    image = torch.rand(3, height, width, generator=generator)
    if sigma > 0:
        radius = max(1, int(3 * sigma))
        x = torch.arange(-radius, radius + 1, dtype=torch.float32)
        kernel = torch.exp(-x**2 / (2 * sigma**2))
        kernel = kernel / kernel.sum()
        padded = F.pad(image[:, None], (radius,) * 4, mode="reflect")
        image = F.conv2d(F.conv2d(padded, kernel.view(1, 1, 1, -1)), kernel.view(1, 1, -1, 1))[:, 0]
        low, high = image.amin((1, 2), keepdim=True), image.amax((1, 2), keepdim=True)
        image = (image - low) / (high - low).clamp_min(1e-6)
    return image


def right_view_disparity(disparity: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The right view's disparity (H, W) and where it is known, from the left view's.

    Left pixel x lands at x - d(x) in the right view. Between two neighbouring valid pixels of one
    surface (disparities within :data:`SAME_SURFACE`) the disparity is interpolated linearly, which
    is exact for planes; where several surfaces land on one right pixel the nearest (largest
    disparity) is seen. Right pixels no surface lands on (seen by the right camera only) are not
    valid.
    """
    h, w = disparity.shape
    d0, d1 = disparity[:, :-1], disparity[:, 1:]
    x0 = torch.arange(w - 1, dtype=disparity.dtype, device=disparity.device).expand(h, -1)
    p0, p1 = x0 - d0, x0 + 1 - d1  # the segment's ends in the right view (p1 > p0 on one surface)
    segment = valid[:, :-1] & valid[:, 1:] & ((d1 - d0).abs() < SAME_SURFACE)
    out = torch.full((h, w), -1.0, dtype=disparity.dtype, device=disparity.device)
    rows = torch.arange(h, device=disparity.device)[:, None].expand(h, w - 1)
    for k in (0, 1):  # a segment is shorter than 2 px, so it covers at most two whole pixels
        xr = torch.ceil(p0) + k
        hit = segment & (xr <= p1) & (xr >= 0) & (xr <= w - 1)
        t = (xr - p0) / (p1 - p0).clamp_min(1e-6)
        value = torch.where(hit, d0 + t * (d1 - d0), torch.full_like(d0, -1.0))
        flat = (rows * w + xr.clamp(0, w - 1).long()).reshape(-1)
        out.view(-1).scatter_reduce_(0, flat, value.reshape(-1), reduce="amax")
    seen = out >= 0
    return torch.where(seen, out, torch.zeros(())), seen


def dot_texture(height: int, width: int, generator: torch.Generator,
                style: tuple[float, float, float] | None = None) -> torch.Tensor:
    """(3, H, W) random dots in [0, 1] of ``style`` (blur sigma, mean brightness, contrast: the noise's
    amplitude); by default the blur drawn from :data:`SIGMAS`, the mean uniform over 0.2-0.8 and the
    contrast over 0.2-1."""
    if style is None:
        sigma = SIGMAS[int(torch.randint(len(SIGMAS), (1,), generator=generator))]
        contrast, mean = (float(v) for v in torch.rand(2, generator=generator))
        style = (sigma, 0.2 + 0.6 * mean, 0.2 + 0.8 * contrast)
    sigma, mean, contrast = style
    return (mean + contrast * (random_texture(height, width, sigma, generator) - 0.5)).clamp(0, 1)


def right_from_left(left: torch.Tensor, elsewhere: torch.Tensor,
                    right_view: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """The right view of the (3, H, W) ``left`` image's surfaces: ``left`` read where the right camera
    sees them (``right_view``: :func:`right_view_disparity`), ``elsewhere`` where it sees what the left
    view does not."""
    disp_right, seen = right_view
    w = left.shape[-1]
    source = torch.arange(w, dtype=torch.float32) + disp_right  # where the left view sees it
    right = warp_right_to_left(left[None], -disp_right[None])[0][0]  # left read at source
    return torch.where((seen & (source <= w - 1))[None], right, elsewhere)


def retexture(sample: dict, generator: torch.Generator,
              right_view: tuple[torch.Tensor, torch.Tensor] | None = None) -> dict:
    """``sample`` with ``left``/``right`` replaced by random-dot views of its geometry (the
    disparity and every other key kept): :func:`dot_texture` on the left, what the right camera sees
    of it on the right. ``right_view``: the sample's :func:`right_view_disparity`, where the caller
    has it already."""
    _, h, w = sample["left"].shape
    left, elsewhere = dot_texture(h, w, generator), dot_texture(h, w, generator)
    if right_view is None:
        right_view = right_view_disparity(sample["disparity"], sample["valid"])
    return {**sample, "left": left, "right": right_from_left(left, elsewhere, right_view)}
