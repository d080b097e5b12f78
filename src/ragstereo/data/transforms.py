"""Sample transforms on dicts of tensors: resizing, random crops, colour augmentation; and the
colour statistics of images (the Scene Router's and the mixture gate's input).

A sample holds ``left``/``right`` (3, H, W) float in [0, 1] and, when labelled, ``disparity``
(H, W) in pixels and ``valid`` (H, W) bool (and ``depth`` in metres with ``depth_valid`` where
the record has a depth map; ``objects`` and ``projection`` for detection). Every transform keeps the two
views consistent:
the same crop window and the same colour change for both.
"""

from __future__ import annotations

from dataclasses import replace

import torch
import torch.nn.functional as F

Sample = dict


def resize_disparity(disp: torch.Tensor, valid: torch.Tensor, size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Resize (H, W) disparity to ``size`` without blending invalid zeros into valid pixels.

    Values are a validity-weighted area average (only valid pixels contribute), scaled by the
    width ratio because disparity is measured in pixels of the image it belongs to. A target
    pixel is valid when at least half of its source area was valid.
    """
    h, w = disp.shape
    scale = size[1] / w
    weight = valid.to(torch.float32)[None, None]
    num = F.interpolate((disp * valid)[None, None].float(), size=size, mode="area")
    den = F.interpolate(weight, size=size, mode="area")
    if size[0] > h or size[1] > w:  # upsampling: area falls back to nearest, keep it exact
        num = F.interpolate((disp * valid)[None, None].float(), size=size, mode="nearest")
        den = F.interpolate(weight, size=size, mode="nearest")
    out_valid = den[0, 0] >= 0.5
    out = torch.where(out_valid, num[0, 0] / den[0, 0].clamp_min(1e-6) * scale, torch.zeros(()))
    return out, out_valid


def resize_sample(sample: Sample, size: tuple[int, int]) -> Sample:
    """Resize both views (bilinear, antialiased) and the disparity (see :func:`resize_disparity`)."""
    if "objects" in sample:
        raise ValueError("a detection sample is not resized (its labels and projection are for its own size)")
    out = dict(sample)
    for key in ("left", "right"):
        out[key] = F.interpolate(sample[key][None], size=size, mode="bilinear", align_corners=False,
                                 antialias=True)[0].clamp(0, 1)
    if "disparity" in sample:
        out["disparity"], out["valid"] = resize_disparity(sample["disparity"], sample["valid"], size)
    if "depth" in sample:  # depth does not scale with the image: the same average without the width ratio
        depth, out["depth_valid"] = resize_disparity(sample["depth"], sample["depth_valid"], size)
        out["depth"] = depth * (sample["depth"].shape[1] / size[1])
    return out


def random_crop(sample: Sample, size: tuple[int, int], generator: torch.Generator) -> Sample:
    """The same random (h, w) window from every image of the sample; pads nothing. A detection sample's
    ``projection`` and its objects' 2D boxes move with the window (the 3D boxes stay where they are)."""
    _, h, w = sample["left"].shape
    ch, cw = size
    if ch > h or cw > w:
        raise ValueError(f"crop {size} is larger than the image ({h}, {w})")
    y = int(torch.randint(0, h - ch + 1, (1,), generator=generator))
    x = int(torch.randint(0, w - cw + 1, (1,), generator=generator))
    out = dict(sample)
    for key in ("left", "right"):
        out[key] = sample[key][:, y:y + ch, x:x + cw]
    for key in ("disparity", "valid", "depth", "depth_valid"):
        if key in sample:
            out[key] = sample[key][y:y + ch, x:x + cw]
    if "projection" in sample:  # u' = u - x, v' = v - y: subtract x (y) times the depth row
        p = sample["projection"].clone()
        p[0] -= x * p[2]
        p[1] -= y * p[2]
        out["projection"] = p
    if "objects" in sample:
        out["objects"] = [replace(o, bbox=(o.bbox[0] - x, o.bbox[1] - y, o.bbox[2] - x, o.bbox[3] - y))
                          for o in sample["objects"]]
    return out


def color_augment(sample: Sample, generator: torch.Generator, brightness: float = 0.2,
                  contrast: float = 0.2, gamma: float = 0.15, hue_gain: float = 0.05) -> Sample:
    """Random brightness, contrast, gamma and per-channel gain, identical for both views."""
    def draw(spread: float, n: int = 1) -> torch.Tensor:
        return 1.0 + (torch.rand(n, generator=generator) * 2 - 1) * spread

    b, c, g, gains = draw(brightness), draw(contrast), draw(gamma), draw(hue_gain, 3)
    out = dict(sample)
    for key in ("left", "right"):
        img = sample[key]
        mean = img.mean()
        img = ((img - mean) * c + mean) * b * gains[:, None, None]
        out[key] = img.clamp(0, 1) ** g
    return out


BANDS = 3
COLOUR_FEATURES = BANDS * 7  # per band: RGB means, RGB stds, mean luma gradient


def colour_statistics(images: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1] -> (B, BANDS * 7): per band RGB means, RGB stds, mean gradient."""
    luma = (images * images.new_tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)).sum(1, keepdim=True)
    grad = torch.zeros_like(luma)
    grad[..., :, 1:] += (luma[..., :, 1:] - luma[..., :, :-1]).abs()
    grad[..., 1:, :] += (luma[..., 1:, :] - luma[..., :-1, :]).abs()
    out = []
    for band, g in zip(images.chunk(BANDS, dim=2), grad.chunk(BANDS, dim=2)):
        flat = band.flatten(2)
        out += [flat.mean(2), flat.std(2, unbiased=False), g.flatten(1).mean(1, keepdim=True)]
    return torch.cat(out, 1)
