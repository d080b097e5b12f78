"""Colour transfer for proxy supervision: synthetic pairs take on the colours of a target scene.

Reinhard-style transfer in CIE L*a*b* (D65): each channel of a source image is mapped by
``(x - mu_s) / sigma_s * sigma_t + mu_t`` and converted back to RGB (clipped to [0, 1]). The
target statistics are per channel over the target scene's training images (a whole scene, not
one image). The source statistics of a stereo pair are computed over its two views jointly and
both views get the same mapping, so left/right photometric consistency survives; geometry is
untouched, so the pair's ground truth stays valid. No learned parameters; batched torch, any
device.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

_RGB_TO_XYZ = torch.tensor([[0.4124564, 0.3575761, 0.1804375],
                            [0.2126729, 0.7151522, 0.0721750],
                            [0.0193339, 0.1191920, 0.9503041]])
_WHITE = torch.tensor([0.95047, 1.0, 1.08883])
_DELTA = 6.0 / 29.0


def _to_linear(c: torch.Tensor) -> torch.Tensor:
    return torch.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _to_srgb(c: torch.Tensor) -> torch.Tensor:
    c = c.clamp_min(0.0)
    return torch.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def rgb_to_lab(rgb: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) sRGB in [0, 1] -> L*a*b* (L in 0..100)."""
    m = _RGB_TO_XYZ.to(rgb)
    xyz = torch.einsum("ij,bjhw->bihw", m, _to_linear(rgb.clamp(0.0, 1.0))) / _WHITE.to(rgb).view(1, 3, 1, 1)
    f = torch.where(xyz > _DELTA**3, xyz.clamp_min(1e-12) ** (1 / 3), xyz / (3 * _DELTA**2) + 4 / 29)
    fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
    return torch.stack([116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)], 1)


def lab_to_rgb(lab: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`rgb_to_lab`, clipped to [0, 1]."""
    fy = (lab[:, 0] + 16) / 116
    f = torch.stack([fy + lab[:, 1] / 500, fy, fy - lab[:, 2] / 200], 1)
    xyz = torch.where(f > _DELTA, f**3, 3 * _DELTA**2 * (f - 4 / 29)) * _WHITE.to(lab).view(1, 3, 1, 1)
    rgb = torch.einsum("ij,bjhw->bihw", torch.linalg.inv(_RGB_TO_XYZ.double()).to(lab), xyz)
    return _to_srgb(rgb).clamp(0.0, 1.0)


@dataclass(frozen=True)
class ColourStats:
    """Per-channel L*a*b* mean and standard deviation, (3,) each."""

    mean: torch.Tensor
    std: torch.Tensor

    def to(self, device) -> "ColourStats":
        return ColourStats(self.mean.to(device), self.std.to(device))

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}


class StatsAccumulator:
    """Per-channel L*a*b* statistics over many images, one image (or batch) at a time."""

    def __init__(self):
        self.n, self.total, self.squares = 0, torch.zeros(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64)

    def add(self, images: torch.Tensor) -> None:
        lab = rgb_to_lab(images.float()).double().transpose(0, 1).flatten(1)  # (3, pixels)
        self.n += lab.shape[1]
        self.total += lab.sum(1).cpu()
        self.squares += (lab**2).sum(1).cpu()

    def result(self) -> ColourStats:
        if not self.n:
            raise ValueError("no images to compute colour statistics from")
        mean = self.total / self.n
        std = (self.squares / self.n - mean**2).clamp_min(1e-12).sqrt()
        return ColourStats(mean.float(), std.float())


def scene_colour_stats(records) -> ColourStats:
    """Target statistics over the left and right images of ``records`` (labels never read)."""
    from ragstereo.data.dataset import load_record

    acc = StatsAccumulator()
    for record in records:
        sample = load_record(record, with_labels=False)
        acc.add(torch.stack([sample["left"], sample["right"]]))
    return acc.result()


def transfer_pair(left: torch.Tensor, right: torch.Tensor, target: ColourStats) -> tuple[torch.Tensor, torch.Tensor]:
    """Map each pair of the batch (B, 3, H, W) to ``target``'s statistics, one mapping per pair."""
    b = left.shape[0]
    lab = rgb_to_lab(torch.cat([left, right], 0))
    pair = torch.cat([lab[:b], lab[b:]], 3).flatten(2)  # (B, 3, 2 H W): both views together
    mean, std = pair.mean(2), pair.std(2, unbiased=False).clamp_min(1e-6)
    mean, std = torch.cat([mean, mean]), torch.cat([std, std])
    t_mean, t_std = target.mean.to(lab).view(1, 3, 1, 1), target.std.to(lab).view(1, 3, 1, 1)
    moved = (lab - mean[:, :, None, None]) / std[:, :, None, None] * t_std + t_mean
    rgb = lab_to_rgb(moved)
    return rgb[:b], rgb[b:]


def with_colour_target(records, target: ColourStats | None) -> list:
    """The records, read with their colours transferred to ``target`` (unchanged when None)."""
    from dataclasses import replace

    if target is None:
        return list(records)
    return [replace(r, meta={**r.meta, "colour_target": target.to_dict()}) for r in records]
