"""Random-dot pairs of random planes: a pretraining source that only matching can explain.

Each pair's left-view disparity is piecewise planar: a background plane and 0-4 rectangles in
front of it, each a plane of its own (disparity ``a + b x + c y``: its level at the image centre
uniform over the range, slanted up to :data:`MAX_SLOPE` px per px, clamped to the range), painted
far to near so that what covers a region is (on average over the image) nearer than what it
covers. Clamping puts a share of the pixels at exactly 0 and at the top of the range, so that the
range's ends are learnt as well as its middle. The images are random dots over that geometry
(:mod:`ragstereo.data.retexture`: the left view a blurred noise, the right view the same noise
moved by what the right camera sees). Two kinds: :data:`DOTS` (``synthetic-dots``), one texture
of strong dots over the whole pair and nothing else, which a network from random weights learns
to match; :data:`DOTS_SURFACES` (``synthetic-dots-surfaces``), each plane dots of its own blur,
brightness and contrast (log-uniform down to :data:`MIN_CONTRAST`: faint surfaces, whose
disparity comes from their edges), then each view through its own camera (:mod:`camera`: blur,
vignetting, gain, noise); from random weights a network stays on the mean-disparity plateau
longer there, so it is a second stage (``ragstereo pretrain --init``); :data:`PHOTO_PLANES`
(``synthetic-photo-planes``), each plane a crop of a photograph (:mod:`photos`) instead of dots, then
the cameras, for surfaces with the structure of real ones. There is no scene to
recognise: the disparities are uniform over the range wherever they are in the image.

The range is a share of the image width (:data:`RANGE_OF_WIDTH`), so that it fits each preset's
``maxdisp`` (``cpu``: 264 px wide, 0-35.6 px against maxdisp 36).
"""

from __future__ import annotations

import numpy as np
import torch

from ragstereo.data.retexture import SIGMAS, dot_texture, right_from_left, right_view_disparity
from ragstereo.data.synthetic.camera import apply_camera, sample_camera
from ragstereo.data.synthetic.photos import photo_texture
from ragstereo.data.synthetic.render import Camera

DOTS = "dots"  # road types of scenes of random-dot planes (not rendered worlds): one strong texture per pair,
DOTS_SURFACES = "dots-surfaces"  # or each plane its own dots, faint ones too, and the camera stage
PHOTO_PLANES = "photo-planes"  # or each plane a crop of a photograph, and the camera stage
DOT_KINDS = (DOTS, DOTS_SURFACES, PHOTO_PLANES)
RANGE_OF_WIDTH = 0.135  # largest disparity, as a share of the image width
MAX_SLOPE = 0.15        # px of disparity per px of image, along x and along y
MAX_RECTANGLES = 4
MIN_CONTRAST = 0.03  # the faintest plane's dots in DOTS_SURFACES (amplitude of the noise, images in 0-1)


def _plane(rng: np.random.Generator, height: int, width: int, top: float) -> np.ndarray:
    """A plane of level uniform over [0, top] at the image centre, slanted up to MAX_SLOPE along x and y
    (it may leave the range towards the borders: :func:`planes_disparity` clamps)."""
    gx, gy = rng.uniform(-MAX_SLOPE, MAX_SLOPE, 2)
    level = rng.uniform(0.0, top)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    return (level + gx * (xx - width / 2) + gy * (yy - height / 2)).astype(np.float32)


def planes_disparity(rng: np.random.Generator, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) float32 disparity in [0, RANGE_OF_WIDTH x width] and (H, W) int labels of the plane each
    pixel shows: planes sorted far to near (by mean disparity), the farthest (label 0) the
    background, each nearer one a rectangle painted over the farther."""
    top = RANGE_OF_WIDTH * width
    planes = [_plane(rng, height, width, top) for _ in range(1 + int(rng.integers(0, MAX_RECTANGLES + 1)))]
    background, *rectangles = sorted(planes, key=lambda p: float(p.mean()))
    disparity, labels = background.copy(), np.zeros((height, width), dtype=np.int64)
    for label, plane in enumerate(rectangles, start=1):
        h = int(rng.integers(max(4, height // 12), height + 1))
        w = int(rng.integers(max(4, width // 12), width + 1))
        y, x = int(rng.integers(0, height - h + 1)), int(rng.integers(0, width - w + 1))
        region = (slice(y, y + h), slice(x, x + w))
        disparity[region], labels[region] = plane[region], label
    return np.clip(disparity, 0.0, top).astype(np.float32), labels


def _style(rng: np.random.Generator) -> tuple[float, float, float]:
    """A plane's dots (:func:`dot_texture`'s style): blur from SIGMAS, mean brightness uniform over 0.2-0.8,
    contrast log-uniform over MIN_CONTRAST-1 (as many faint textures as strong ones)."""
    sigma, mean = float(rng.choice(SIGMAS)), float(rng.uniform(0.2, 0.8))
    return sigma, mean, float(np.exp(rng.uniform(np.log(MIN_CONTRAST), 0.0)))


def _paint(labels: np.ndarray, textures: list[torch.Tensor]) -> torch.Tensor:
    """(3, H, W): each pixel from the (3, H, W) texture of the plane ``labels`` names there."""
    image = torch.zeros_like(textures[0])
    for label, texture in enumerate(textures):
        image = torch.where(torch.from_numpy(labels == label), texture, image)
    return image


def dots_pair(cam: Camera, seq: np.random.SeedSequence, kind: str = DOTS) -> dict[str, np.ndarray]:
    """One pair with the keys of :func:`ragstereo.data.synthetic.render_stereo_pair` (``left_clean``
    and ``right_clean`` are the dots before the cameras; ``depth`` is focal x baseline / disparity).
    ``kind`` :data:`DOTS`: one texture of strong dots over the whole pair, no camera; :data:`DOTS_SURFACES`:
    each plane dots of its own blur, brightness and contrast, then each view through its camera;
    :data:`PHOTO_PLANES`: each plane a crop of a photograph, then the cameras."""
    if kind not in DOT_KINDS:
        raise ValueError(f"dots kind must be one of {DOT_KINDS}, got {kind!r}")
    geometry_rng, texture_rng, camera_rng, left_rng, right_rng = (np.random.default_rng(s) for s in seq.spawn(5))
    disp, labels = planes_disparity(geometry_rng, cam.height, cam.width)
    valid = np.ones_like(disp, dtype=bool)
    generator = torch.Generator().manual_seed(int(texture_rng.integers(0, 2**62)))
    right_view = right_view_disparity(torch.from_numpy(disp), torch.from_numpy(valid))
    if kind == DOTS:
        left, elsewhere = dot_texture(cam.height, cam.width, generator), dot_texture(cam.height, cam.width, generator)
    elif kind == PHOTO_PLANES:
        left = _paint(labels, [photo_texture(cam.height, cam.width, texture_rng) for _ in range(int(labels.max()) + 1)])
        elsewhere = photo_texture(cam.height, cam.width, texture_rng)  # only the right camera sees: a photo too
    else:
        styles = [_style(texture_rng) for _ in range(int(labels.max()) + 1)]
        left = _paint(labels, [dot_texture(cam.height, cam.width, generator, style) for style in styles])
        elsewhere = dot_texture(cam.height, cam.width, generator, styles[0])  # only the right camera sees: background
    right = right_from_left(left, elsewhere, right_view)
    clean = [view.permute(1, 2, 0).numpy().astype(np.float64) for view in (left, right)]
    disp_right, valid_right = (t.numpy() for t in right_view)
    styled = clean
    if kind != DOTS:
        camera = sample_camera(camera_rng)
        styled = [np.clip(apply_camera(img, camera, i, rng), 0.0, 1.0)
                  for i, (img, rng) in enumerate(zip(clean, (left_rng, right_rng)))]
    depth = np.where(disp > 0.25, cam.focal * cam.baseline / np.maximum(disp, 0.25), np.inf)
    return {"left": styled[0], "right": styled[1], "left_clean": clean[0], "right_clean": clean[1],
            "disparity": disp, "valid": valid, "disparity_right": disp_right.astype(np.float32),
            "valid_right": valid_right, "depth": depth.astype(np.float32), "road_type": kind}
