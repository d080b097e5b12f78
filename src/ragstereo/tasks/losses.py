"""Training losses: supervised smooth L1 and the self-supervised photometric + smoothness loss.

Shapes: disparity (B, H, W) in pixels of the left view; images (B, 3, H, W) in [0, 1].
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def supervised_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, maxdisp: int) -> torch.Tensor:
    """Smooth L1 between prediction and ground truth over valid pixels with 0 < d < maxdisp.

    Returns 0 (with a gradient path) when no pixel qualifies, so a batch without usable labels
    does not produce NaN.
    """
    mask = valid & (target > 0) & (target < maxdisp)
    if not mask.any():
        return pred.sum() * 0.0
    return F.smooth_l1_loss(pred[mask], target[mask], reduction="mean")


def silog_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, max_depth: float,
               variance_focus: float = 0.85, min_depth: float = 1e-3) -> torch.Tensor:
    """Scale-invariant log loss of monocular depth (Eigen et al. 2014, as BTS and NewCRFs train):
    ``10 * sqrt(mean(g^2) - variance_focus * mean(g)^2)``, ``g = log p - log t`` over valid pixels
    whose true depth lies in (``min_depth``, ``max_depth``). Returns 0 (with a gradient path) when
    no pixel qualifies."""
    mask = valid & (target > min_depth) & (target < max_depth)
    if not mask.any():
        return pred.sum() * 0.0
    g = torch.log(pred[mask].clamp_min(min_depth)) - torch.log(target[mask])
    return 10.0 * ((g**2).mean() - variance_focus * g.mean() ** 2).clamp_min(1e-12).sqrt()


def warp_right_to_left(right: torch.Tensor, disparity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample the right image at x - d for every left pixel (bilinear).

    Returns the reconstruction of the left view (B, 3, H, W) and a mask (B, 1, H, W) of pixels
    whose sample fell inside the right image. Pixel x maps to the normalised coordinate
    (2x + 1) / W - 1, which is what ``grid_sample(align_corners=False)`` expects, so a known
    integer shift reproduces the image exactly.
    """
    b, _, h, w = right.shape
    ys, xs = torch.meshgrid(torch.arange(h, device=right.device, dtype=right.dtype),
                            torch.arange(w, device=right.device, dtype=right.dtype), indexing="ij")
    x_src = xs[None] - disparity
    grid = torch.stack([(2 * x_src + 1) / w - 1, ((2 * ys + 1) / h - 1).expand_as(x_src)], dim=-1)
    warped = F.grid_sample(right, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    inside = ((x_src >= 0) & (x_src <= w - 1)).unsqueeze(1)
    return warped, inside


def ssim_dissimilarity(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 clipped to [0, 1], SSIM over 3x3 windows at stride 1 (C1 = 0.01^2, C2 = 0.03^2)."""
    c1, c2 = 0.01**2, 0.03**2
    pad = lambda t: F.pad(t, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(pad(x), 3, 1), F.avg_pool2d(pad(y), 3, 1)
    sigma_x = F.avg_pool2d(pad(x * x), 3, 1) - mu_x**2
    sigma_y = F.avg_pool2d(pad(y * y), 3, 1) - mu_y**2
    sigma_xy = F.avg_pool2d(pad(x * y), 3, 1) - mu_x * mu_y
    ssim = ((2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sigma_x + sigma_y + c2))
    return ((1 - ssim) / 2).clamp(0, 1)


def photometric_error(left: torch.Tensor, reconstruction: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Per-pixel alpha * SSIM term + (1 - alpha) * L1, averaged over channels: (B, 1, H, W)."""
    ssim = ssim_dissimilarity(left, reconstruction).mean(1, keepdim=True)
    l1 = (left - reconstruction).abs().mean(1, keepdim=True)
    return alpha * ssim + (1 - alpha) * l1


def smoothness_loss(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware first-order smoothness: mean |grad d| exp(-mean_c |grad I|) in x and y.

    The disparity is divided by its per-image mean first, so the term does not push the scale
    of the prediction down.
    """
    d = disparity.unsqueeze(1)
    d = d / (d.mean(dim=(2, 3), keepdim=True) + 1e-7)
    dx, dy = (d[..., :, 1:] - d[..., :, :-1]).abs(), (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(1, keepdim=True)
    iy = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def self_supervised_loss(disparity: torch.Tensor, left: torch.Tensor, right: torch.Tensor,
                         smooth_weight: float = 0.1, alpha: float = 0.85) -> torch.Tensor:
    """Photometric reconstruction of the left view from the warped right view, masked where the
    warp leaves the image, plus ``smooth_weight`` times the edge-aware smoothness."""
    reconstruction, inside = warp_right_to_left(right, disparity)
    err = photometric_error(left, reconstruction, alpha)
    mask = inside.to(err.dtype)
    photometric = (err * mask).sum() / mask.sum().clamp_min(1.0)
    return photometric + smooth_weight * smoothness_loss(disparity, left)
