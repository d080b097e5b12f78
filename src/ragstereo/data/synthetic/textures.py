"""Procedural surface textures, low-passed by the pixel footprint so point sampling never aliases.

A texture is evaluated at surface coordinates (u, v) in metres. ``fp_u`` and ``fp_v`` are the
world size of one pixel along each coordinate; every octave or pattern edge finer than that
fades to its mean. Patterns are box-filtered analytically (integrals of pulse trains).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Material:
    """Albedo ``color`` modulated by multi-octave value noise, plus an optional pattern overlay.

    ``pattern`` names an entry of :data:`PATTERNS`; its parameters sit in ``params``.
    """

    color: tuple[float, float, float]
    noise_amp: float = 0.25
    noise_freq: float = 1.0
    octaves: int = 5
    seed: int = 0
    pattern: str | None = None
    params: dict = field(default_factory=dict, hash=False, compare=False)


# ----------------------------------------------------------------------------------------------
# Noise


def _hash(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Integer lattice hash to [0, 1). int64 products wrap, which keeps the low 32 bits exact."""
    with np.errstate(over="ignore"):
        salt = ((seed + 1) * 1442695041) & 0xFFFFFFFF
        h = (ix * 374761393 + iy * 668265263 + salt) & 0xFFFFFFFF
        h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
        h = h ^ (h >> 16)
    return (h & 0xFFFFFF).astype(np.float64) / float(0x1000000)


def value_noise(u: np.ndarray, v: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [-1, 1] with unit lattice spacing."""
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = u - iu, v - iv
    su, sv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
    iu, iv = iu.astype(np.int64), iv.astype(np.int64)
    n00, n10 = _hash(iu, iv, seed), _hash(iu + 1, iv, seed)
    n01, n11 = _hash(iu, iv + 1, seed), _hash(iu + 1, iv + 1, seed)
    top = n00 + (n10 - n00) * su
    bottom = n01 + (n11 - n01) * su
    return 2.0 * (top + (bottom - top) * sv) - 1.0


def fbm(u: np.ndarray, v: np.ndarray, freq: float, octaves: int, footprint: np.ndarray,
        seed: int) -> np.ndarray:
    """Fractal noise, roughly in [-1, 1]; octaves above half the sampling rate fade out."""
    total = np.zeros_like(u)
    norm = 0.0
    for o in range(octaves):
        fr = freq * 2.0**o
        amp = 0.55**o
        weight = np.clip((0.5 - fr * footprint) / 0.25, 0.0, 1.0)
        if np.any(weight > 0):
            total += weight * amp * value_noise(u * fr, v * fr, seed * 131 + o)
        norm += amp
    return total / norm


# ----------------------------------------------------------------------------------------------
# Box-filtered patterns: each returns (coverage in [0, 1], overlay colour)


def _pulse_integral(x: np.ndarray, period: float, lo: float, hi: float) -> np.ndarray:
    """Integral from 0 to x of a pulse train that is 1 on [lo, hi) * period of each period."""
    cycles = np.floor(x / period)
    rest = x - cycles * period
    return cycles * (hi - lo) * period + np.clip(rest - lo * period, 0.0, (hi - lo) * period)


def pulse_coverage(x: np.ndarray, fp: np.ndarray, period: float, lo: float, hi: float) -> np.ndarray:
    """Share of a pixel of width ``fp`` centred at ``x`` covered by the pulse train."""
    fp = np.maximum(fp, 1e-6)
    cov = (_pulse_integral(x + fp / 2, period, lo, hi) - _pulse_integral(x - fp / 2, period, lo, hi))
    return np.clip(cov / fp, 0.0, 1.0)


def band_coverage(x: np.ndarray, fp: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Share of a pixel of width ``fp`` centred at ``x`` inside the single band [lo, hi)."""
    fp = np.maximum(fp, 1e-6)
    return np.clip((np.clip(x + fp / 2, lo, hi) - np.clip(x - fp / 2, lo, hi)) / fp, 0.0, 1.0)


def _windows(u, v, fp_u, fp_v, p):
    cov = pulse_coverage(u, fp_u, p["period_u"], 0.25, 0.75) * pulse_coverage(
        v + p.get("offset_v", 0.0), fp_v, p["period_v"], 0.3, 0.75)
    return cov, np.asarray(p["window_color"])


def _lanes(u, v, fp_u, fp_v, p):
    cov = np.zeros_like(u)
    half = p.get("line_width", 0.15) / 2
    for x in p["solid"]:
        cov = np.maximum(cov, band_coverage(u, fp_u, x - half, x + half))
    for x in p["dashed"]:
        dash = pulse_coverage(v, fp_v, p.get("dash_period", 9.0), 0.0, p.get("dash_duty", 0.35))
        cov = np.maximum(cov, band_coverage(u, fp_u, x - half, x + half) * dash)
    return cov, np.asarray(p.get("line_color", (0.85, 0.85, 0.8)))


def _stripes(u, v, fp_u, fp_v, p):
    coord, fp = (u, fp_u) if p.get("along", "u") == "u" else (v, fp_v)
    return pulse_coverage(coord, fp, p["period"], 0.0, p.get("duty", 0.5)), np.asarray(p["stripe_color"])


def _tiles(u, v, fp_u, fp_v, p):
    gap = p.get("gap", 0.06)
    per = p["period"]
    grout = 1.0 - pulse_coverage(u, fp_u, per, gap / per, 1.0) * pulse_coverage(v, fp_v, per, gap / per, 1.0)
    return grout, np.asarray(p["grout_color"])


PATTERNS: dict[str, Callable] = {"windows": _windows, "lanes": _lanes, "stripes": _stripes,
                                 "tiles": _tiles}


def albedo(mat: Material, u: np.ndarray, v: np.ndarray, fp_u: np.ndarray,
           fp_v: np.ndarray) -> np.ndarray:
    """Surface colour (N, 3) before lighting."""
    base = np.asarray(mat.color, dtype=np.float64)
    n = fbm(u, v, mat.noise_freq, mat.octaves, np.maximum(fp_u, fp_v), mat.seed)
    col = base[None, :] * (1.0 + mat.noise_amp * n)[:, None]
    if mat.pattern is not None:
        cov, over = PATTERNS[mat.pattern](u, v, fp_u, fp_v, mat.params)
        col = col * (1 - cov[:, None]) + over[None, :] * cov[:, None]
    return np.clip(col, 0.0, 1.0)


def shade(albedo_rgb: np.ndarray, normals: np.ndarray, light: np.ndarray, ambient: float,
          diffuse: float) -> np.ndarray:
    """Lambertian shading; view-independent, so both views agree."""
    lambert = np.clip(np.atleast_2d(normals) @ light, 0.0, None)
    return albedo_rgb * (ambient + diffuse * lambert)[:, None]


def sky_color(a: np.ndarray, b: np.ndarray, sky: dict) -> np.ndarray:
    """Sky by viewing direction (a, b) = ((u - cx) / f, (v - cy) / f): the same in both views."""
    horizon = np.asarray(sky.get("horizon", (0.75, 0.82, 0.9)))
    zenith = np.asarray(sky.get("zenith", (0.35, 0.55, 0.85)))
    elev = np.clip(-b * 2.5, 0.0, 1.0)[:, None]
    col = horizon[None] * (1 - elev) + zenith[None] * elev
    amp = sky.get("cloud_amp", 0.1)
    if amp > 0:
        clouds = fbm(a * 3.0, b * 6.0, 1.0, 4, np.full_like(a, 0.02), sky.get("seed", 0))
        col = col + amp * np.clip(clouds, 0.0, None)[:, None]
    return np.clip(col, 0.0, 1.0)
