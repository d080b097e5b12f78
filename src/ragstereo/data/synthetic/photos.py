"""Natural-photo textures for the procedural planes (``synthetic-photo-planes``, a pretraining source).

The random-dot sources teach matching, but their textures are noise: a real pair's surfaces carry
edges, gradients, repeated structure and flat patches that no dot texture has. This module paints a
plane with a crop of one of the photographs scikit-image ships (:data:`PHOTOS`; the Middlebury
Motorcycle pair, which the real-pair benchmarks score, is not among them), zoomed, flipped,
turned by quarter turns and given a colour gain, as FlyingThings3D textures its objects with photos.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F

PHOTOS = ("astronaut", "camera", "coffee", "chelsea", "rocket", "hubble_deep_field", "immunohistochemistry",
          "coins", "page", "text", "moon", "brick", "grass", "gravel", "retina", "clock")
ZOOM = (0.5, 2.0)   # a crop's scale against the photo's own pixels (log-uniform)
GAIN = (0.6, 1.4)   # per-channel gain after the crop, then clipped to [0, 1]


@lru_cache(maxsize=1)
def photos() -> tuple[torch.Tensor, ...]:
    """The :data:`PHOTOS` as (3, H, W) float tensors in [0, 1] (grey ones repeated over the channels)."""
    try:
        from skimage import data
    except ImportError as error:
        raise RuntimeError("synthetic-photo-planes textures its planes with scikit-image's photos: "
                           "pip install 'ragstereo[realdata]'") from error
    out = []
    for name in PHOTOS:
        image = np.asarray(getattr(data, name)(), dtype=np.float32)
        image = image / 255.0 if image.max() > 1 else image
        image = np.repeat(image[..., None], 3, axis=2) if image.ndim == 2 else image[..., :3]
        out.append(torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))))
    return tuple(out)


def photo_texture(height: int, width: int, rng: np.random.Generator) -> torch.Tensor:
    """(3, H, W) in [0, 1]: a random crop of a random photo at a random zoom, flip, quarter turn and gain."""
    photo = photos()[int(rng.integers(len(PHOTOS)))]
    photo = torch.rot90(photo, int(rng.integers(4)), dims=(1, 2))
    if rng.random() < 0.5:
        photo = photo.flip(2)
    zoom = float(np.exp(rng.uniform(*np.log(ZOOM))))
    _, ph, pw = photo.shape
    zoom = max(zoom, height / ph, width / pw)  # the crop must cover the image
    scaled = F.interpolate(photo[None], size=(max(height, round(ph * zoom)), max(width, round(pw * zoom))),
                           mode="bilinear", align_corners=False, antialias=zoom < 1)[0]
    y = int(rng.integers(0, scaled.shape[1] - height + 1))
    x = int(rng.integers(0, scaled.shape[2] - width + 1))
    gain = torch.from_numpy(rng.uniform(*GAIN, 3).astype(np.float32)).view(3, 1, 1)
    return (scaled[:, y:y + height, x:x + width] * gain).clamp(0.0, 1.0)
