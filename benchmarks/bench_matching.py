"""Does a model match, or guess from the image? Its error on random-dot stereograms.

    python benchmarks/bench_matching.py [MODEL ...] [--size 120x264] [--disparities 2,4,...] [--seed 0]

A random-dot pair has no monocular cue at all: the left view is noise (per pixel, or blurred by a
Gaussian of sigma 1 or 2 px), the right view the same noise shifted by a constant disparity d
(right(x) = left(x + d), sampled bilinearly, so d need not be whole). Only matching finds d. For
each model (default: the shipped base network) and OpenCV SGBM beside it (3-way, the range rounded
up to 16, gaps filled as the KITTI devkit does) it prints the mean absolute error in px over the
pixels that are visible in both views and 10 px away from the border, per d and texture. A network
that answers the same few pixels whatever d is guesses from the image and will not transfer to
pairs that no one rendered.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from ragstereo.cli.common import size_type
from ragstereo.data.retexture import random_texture
from ragstereo.tasks.losses import warp_right_to_left
from ragstereo.inference.model import load_model
from ragstereo.inference.pretrained import shipped_base_model

TEXTURES = (0.0, 1.0, 2.0)  # Gaussian sigma of the noise, px (0: per-pixel noise)
MARGIN = 10


def random_dot_pair(height: int, width: int, disparity: float, sigma: float,
                    generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Left and right (3, H, W) views of a fronto-parallel noise plane at ``disparity`` px."""
    pad = int(np.ceil(disparity)) + 1
    texture = random_texture(height, width + pad, sigma, generator)
    shift = torch.full((1, height, width + pad), -float(disparity))  # the right view reads x + d
    return texture[:, :, :width], warp_right_to_left(texture[None], shift)[0][0][:, :, :width]


def scored(disp: np.ndarray, disparity: float) -> float:
    """Mean absolute error over the pixels seen by both views, away from the border."""
    seen = disp[MARGIN:-MARGIN, MARGIN:-max(MARGIN, int(np.ceil(disparity)))]
    return float(np.abs(seen - disparity).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", help="model folders (default: the shipped base network)")
    parser.add_argument("--size", type=size_type, default=(120, 264), help="HxW of the pairs")
    parser.add_argument("--disparities", default="2,4,8,12,16,20,24,28,32")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-sgbm", action="store_true")
    args = parser.parse_args()
    disparities = [float(d) for d in args.disparities.split(",")]
    height, width = args.size
    paths = args.models or [str(shipped_base_model())]
    predictors = {}
    for path in paths:
        model, _ = load_model(path)
        model.eval()
        predictors[path] = model
    maxdisp = max(m.config.maxdisp for m in predictors.values())
    if not args.no_sgbm:
        from ragstereo.inference.sgbm import sgbm_disparity

        predictors["sgbm"] = None
    print(f"random-dot pairs {height} x {width}, seed {args.seed}: mean absolute error (px) per disparity")
    for name, model in predictors.items():
        print(f"\n{name}" + ("" if model is None else f"  (maxdisp {model.config.maxdisp})"))
        print(f"{'sigma':>6s} " + " ".join(f"{'d=' + format(d, 'g'):>6s}" for d in disparities) + f" {'mean':>6s}")
        for sigma in TEXTURES:
            generator = torch.Generator().manual_seed(args.seed)  # every model sees the same pairs
            errors = []
            for d in disparities:
                left, right = random_dot_pair(height, width, d, sigma, generator)
                if model is None:
                    out = sgbm_disparity(left.permute(1, 2, 0).numpy(), right.permute(1, 2, 0).numpy(), maxdisp)
                else:
                    with torch.no_grad():
                        out = model(left[None], right[None])[0].numpy()
                errors.append(scored(out, d))
            print(f"{sigma:6g} " + " ".join(f"{e:6.2f}" for e in errors) + f" {np.mean(errors):6.2f}")


if __name__ == "__main__":
    main()
