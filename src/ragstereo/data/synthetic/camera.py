"""The sensor stage every rendered view goes through, whatever the weather.

Real stereo rigs are two cameras, not one: each has its own gain and white balance (a few per
cent apart even after calibration), its own noise, and the same lens blur and vignetting. The
per-pair parameters are shared; noise is drawn per view. Vignetting falls off with the distance
to the image centre, so corresponding pixels (at different columns in the two views) are darkened
differently, as in real pairs.
"""

from __future__ import annotations

import numpy as np

Rng = np.random.Generator


def sample_camera(rng: Rng) -> dict:
    return {
        "gain": (float(rng.normal(1.0, 0.03)), float(rng.normal(1.0, 0.03))),
        "white_balance": (tuple(rng.normal(1.0, 0.015, 3)), tuple(rng.normal(1.0, 0.015, 3))),
        "noise": float(rng.uniform(0.004, 0.012)),
        "blur": float(rng.uniform(0.35, 0.7)),
        "vignetting": float(rng.uniform(0.1, 0.3)),
    }


def _gaussian_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    radius = max(1, int(np.ceil(2.5 * sigma)))
    x = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    kernel /= kernel.sum()
    out = img
    for axis in (0, 1):
        pad = [(0, 0)] * img.ndim
        pad[axis] = (radius, radius)
        padded = np.pad(out, pad, mode="edge")
        out = sum(k * np.take(padded, np.arange(i, i + img.shape[axis]), axis=axis) for i, k in enumerate(kernel))
    return out


def apply_camera(img: np.ndarray, params: dict, view: int, rng: Rng) -> np.ndarray:
    """Lens (blur, vignetting), then sensor (gain, white balance, noise) of camera ``view`` (0 left, 1 right)."""
    h, w = img.shape[:2]
    img = _gaussian_blur(img, params["blur"])
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    img = img * (1.0 - params["vignetting"] * r2)[..., None]
    img = img * params["gain"][view] * np.asarray(params["white_balance"][view])[None, None, :]
    return img + rng.normal(0.0, params["noise"], img.shape)
