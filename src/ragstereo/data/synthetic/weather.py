"""Scene styles: physically motivated weather applied to a rendered stereo pair.

A style has two halves. ``sample`` draws the per-pair parameters (lighting for the renderer and
the settings of the image effects), shared by both views. ``apply`` turns one rendered view into
the styled image, given its true depth and a generator of its own for the effects that differ
between the two cameras (rain streaks, sensor noise).

- ``neutral``: plain daylight, no effect (the proxy source and the road-type stream).
- ``cloudy``: flat diffuse light, low contrast, a grey cast.
- ``foggy``: Koschmieder's model I = J t + A (1 - t), t = exp(-beta z) from the true depth.
- ``rainy``: dark, blue cast, wet haze, streaks that differ between the two views, sensor noise.
- ``sunny``: hard directional light, saturated colours, glare around the sun, clipped highlights.
- ``any``: one of the above drawn per pair (neutral twice as often): the pretraining source's.
- ``night``: dark, noisy, lit by headlights that fade with depth (the unseen scene of ``study unseen``).
- ``overcast``, ``bright``, ``mist``, ``fog``: blends of two of the above whose per-pair weights
  overlap between scenes (:func:`blend`), for a stream whose scenes are hard to tell apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

Rng = np.random.Generator


@dataclass(frozen=True)
class Style:
    sample: Callable[[Rng], dict]
    apply: Callable[[np.ndarray, np.ndarray, dict, Rng], np.ndarray]


def _luma(img: np.ndarray) -> np.ndarray:
    return img @ np.array([0.299, 0.587, 0.114])


def _contrast(img: np.ndarray, factor: float, pivot: float) -> np.ndarray:
    return pivot + (img - pivot) * factor


def _saturation(img: np.ndarray, factor: float) -> np.ndarray:
    y = _luma(img)[..., None]
    return y + (img - y) * factor


def _haze(img: np.ndarray, depth: np.ndarray, beta: float, airlight) -> np.ndarray:
    t = np.exp(-beta * np.where(np.isfinite(depth), depth, np.inf))[..., None]
    return img * t + np.asarray(airlight)[None, None, :] * (1.0 - t)


def _streaks(shape, rng: Rng, density: float, angle: float, length: float, strength: float) -> np.ndarray:
    """A layer of thin bright rain streaks (H, W), drawn fresh for each view."""
    h, w = shape
    layer = np.zeros(h * w)
    count = int(density * h * w)
    y0, x0 = rng.uniform(0, h, count), rng.uniform(0, w, count)
    lengths = length * rng.uniform(0.5, 1.5, count)
    angles = angle + rng.normal(0, 0.05, count)
    steps = np.linspace(0, 1, max(int(length * 1.5), 2))
    ys = (y0[:, None] + steps[None] * lengths[:, None] * np.cos(angles)[:, None]).astype(np.int64)
    xs = (x0[:, None] + steps[None] * lengths[:, None] * np.sin(angles)[:, None]).astype(np.int64)
    keep = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    np.add.at(layer, (ys * w + xs)[keep], strength)
    return np.clip(layer.reshape(h, w), 0.0, 1.0)


# ----------------------------------------------------------------------------------------------


def _neutral_sample(rng: Rng) -> dict:
    return {"lighting": {"ambient": 0.45, "diffuse": 0.6,
                         "light": (float(rng.uniform(-0.6, 0.6)), -0.8, float(rng.uniform(0.2, 0.6))),
                         "sky": {"cloud_amp": 0.1, "seed": int(rng.integers(1 << 30))}}}


def _neutral_apply(img, depth, p, rng):
    return img


def _cloudy_sample(rng: Rng) -> dict:
    grey = float(rng.uniform(0.55, 0.72))
    return {"lighting": {"ambient": 0.8, "diffuse": 0.12, "light": (0.0, -1.0, 0.1),
                         "sky": {"horizon": (grey + 0.08,) * 3, "zenith": (grey,) * 3, "cloud_amp": 0.12,
                                 "seed": int(rng.integers(1 << 30))}},
            "contrast": float(rng.uniform(0.5, 0.7)), "cast": float(rng.uniform(0.2, 0.35)),
            "grey": (grey, grey + 0.01, grey + 0.03), "saturation": float(rng.uniform(0.45, 0.65))}


def _cloudy_apply(img, depth, p, rng):
    img = _saturation(img, p["saturation"])
    img = _contrast(img, p["contrast"], 0.5)
    return img * (1 - p["cast"]) + np.asarray(p["grey"]) * p["cast"]


def _foggy_sample(rng: Rng) -> dict:
    air = float(rng.uniform(0.72, 0.86))
    return {"lighting": {"ambient": 0.7, "diffuse": 0.2, "light": (0.0, -1.0, 0.2),
                         "sky": {"horizon": (air,) * 3, "zenith": (air,) * 3, "cloud_amp": 0.0}},
            "beta": float(rng.uniform(0.025, 0.06)), "airlight": (air, air + 0.01, air + 0.02)}


def _foggy_apply(img, depth, p, rng):
    return _haze(img, depth, p["beta"], p["airlight"])


def _rainy_sample(rng: Rng) -> dict:
    return {"lighting": {"ambient": 0.5, "diffuse": 0.15, "light": (0.0, -1.0, 0.2),
                         "sky": {"horizon": (0.42, 0.44, 0.5), "zenith": (0.3, 0.32, 0.38), "cloud_amp": 0.15,
                                 "seed": int(rng.integers(1 << 30))}},
            "gain": float(rng.uniform(0.5, 0.65)), "cast": (0.82, 0.9, 1.12),
            "beta": float(rng.uniform(0.008, 0.02)), "angle": float(rng.normal(0.0, 0.25)),
            "density": float(rng.uniform(0.0015, 0.003)), "noise": float(rng.uniform(0.015, 0.03))}


def _rainy_apply(img, depth, p, rng):
    h, w = depth.shape
    img = _haze(img, depth, p["beta"], (0.45, 0.47, 0.52))
    img = img * p["gain"] * np.asarray(p["cast"])
    streaks = _streaks((h, w), rng, p["density"], p["angle"], max(h / 12, 3.0), 0.3)
    img = img + streaks[..., None] * np.array([0.8, 0.85, 0.95])
    return img + rng.normal(0.0, p["noise"], img.shape)


def _sunny_sample(rng: Rng) -> dict:
    sun_x = float(rng.uniform(-0.6, 0.6))
    return {"lighting": {"ambient": 0.28, "diffuse": 1.05, "light": (sun_x, -0.7, 0.5),
                         "sky": {"horizon": (0.6, 0.78, 0.95), "zenith": (0.15, 0.4, 0.85), "cloud_amp": 0.05,
                                 "seed": int(rng.integers(1 << 30))}},
            "saturation": float(rng.uniform(1.3, 1.6)), "contrast": float(rng.uniform(1.15, 1.35)),
            "sun": (float(rng.uniform(0.1, 0.9)), float(rng.uniform(-0.1, 0.25))),
            "glare": float(rng.uniform(0.35, 0.7)), "glare_size": float(rng.uniform(0.15, 0.3))}


def _sunny_apply(img, depth, p, rng):
    h, w = depth.shape
    img = _contrast(_saturation(img, p["saturation"]), p["contrast"], 0.45)
    # the sun is at infinity: its glare sits at the same pixels in both views
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx / w - p["sun"][0]) ** 2 + (yy / h - p["sun"][1]) ** 2) / p["glare_size"] ** 2
    glare = p["glare"] * np.exp(-r2)
    return img + glare[..., None] * np.array([1.0, 0.95, 0.8])


def _night_sample(rng: Rng) -> dict:
    return {"lighting": {"ambient": 0.35, "diffuse": 0.35, "light": (0.0, -0.3, 1.0),
                         "sky": {"horizon": (0.08, 0.09, 0.14), "zenith": (0.02, 0.02, 0.05), "cloud_amp": 0.02,
                                 "seed": int(rng.integers(1 << 30))}},
            "gain": float(rng.uniform(0.7, 1.0)), "beam": float(rng.uniform(1.0, 1.6)),
            "noise": float(rng.uniform(0.02, 0.04))}


def _night_apply(img, depth, p, rng):
    h, w = depth.shape
    # headlights: a warm beam on the near road, falling off with depth and away from the centre
    yy, xx = np.mgrid[0:h, 0:w]
    cone = np.exp(-((xx / w - 0.5) ** 2) / 0.08) * np.clip((yy / h - 0.45) * 2.5, 0.0, 1.0)
    near = np.exp(-np.where(np.isfinite(depth), depth, np.inf) / 25.0)
    light = p["gain"] + p["beam"] * cone * near
    img = img * light[..., None] * np.array([1.0, 0.95, 0.8])
    return img + rng.normal(0.0, p["noise"], img.shape)


WEATHERS: dict[str, Style] = {
    "neutral": Style(_neutral_sample, _neutral_apply),
    "cloudy": Style(_cloudy_sample, _cloudy_apply),
    "foggy": Style(_foggy_sample, _foggy_apply),
    "rainy": Style(_rainy_sample, _rainy_apply),
    "sunny": Style(_sunny_sample, _sunny_apply),
    "night": Style(_night_sample, _night_apply),
}


def blend(a: str, b: str, low: float, high: float) -> Style:
    """Weather ``a`` turning into ``b``: per pair a weight w ~ U(low, high); the rendered view gets both
    styles' effects, mixed (1 - w) a + w b, under the lighting of the one that dominates, and a
    time-of-day gain ~ U(0.75, 1.1). Scenes whose weight ranges overlap look alike on many frames
    (the overlapping stream of the router study)."""
    first, second = WEATHERS[a], WEATHERS[b]

    def sample(rng: Rng) -> dict:
        pa, pb = first.sample(rng), second.sample(rng)
        w = float(rng.uniform(low, high))
        return {"lighting": (pb if w > 0.5 else pa)["lighting"], "a": pa, "b": pb, "w": w,
                "gain": float(rng.uniform(0.75, 1.1))}

    def apply(img, depth, p, rng):
        mixed = (1 - p["w"]) * first.apply(img, depth, p["a"], rng) + p["w"] * second.apply(img, depth, p["b"], rng)
        return mixed * p["gain"]

    return Style(sample, apply)


# the overlapping scenes: cloudy into sunny, and a clear day into fog, each split into two scenes whose
# weight ranges share a band (DrivingStereo's sunny and cloudy frames are the paper's hard case)
OVERLAPPING = {"overcast": ("cloudy", "sunny", 0.0, 0.6), "bright": ("cloudy", "sunny", 0.4, 1.0),
               "mist": ("neutral", "foggy", 0.15, 0.65), "fog": ("neutral", "foggy", 0.45, 1.0)}
WEATHERS.update({name: blend(*args) for name, args in OVERLAPPING.items()})


def _any_sample(rng: Rng) -> dict:
    name = str(rng.choice(ANY))
    return {**WEATHERS[name].sample(rng), "weather": name}


def _any_apply(img, depth, p, rng):
    return WEATHERS[p["weather"]].apply(img, depth, p, rng)


ANY = ("neutral", "neutral", "cloudy", "foggy", "rainy", "sunny", "night")
WEATHERS["any"] = Style(_any_sample, _any_apply)  # a weather drawn per pair (the pretraining source)


def get_weather(name: str) -> Style:
    try:
        return WEATHERS[name]
    except KeyError:
        raise ValueError(f"unknown weather {name!r}; known: {sorted(WEATHERS)}") from None
