"""Where a model errs on a real pair, beside SGBM: by texture, by distance to depth edges, by occlusion.

    python benchmarks/bench_regions.py [--model pretrained] [--benchmark middlebury-motorcycle] [--scale S]
                                       [--maxdisp D] [--no-polish]

An EPE says how much a model errs, not where. This splits the valid pixels of each test pair of
``--benchmark`` three ways and prints the model's EPE (at ``predict``'s own scale unless ``--scale``, polished
as ``predict`` polishes unless ``--no-polish``) and OpenCV SGBM's (``ragstereo sgbm``'s settings, the
benchmark's range) in each region:

- textured / textureless: the 25 % of the pixels with the least image gradient in a 9 x 9 window;
- near / away from depth edges: within 3 px of a ground-truth step of more than 1 px;
- occluded / visible: hidden in the right view by a nearer surface, or out of its view (ground truth).

Then the error a per-pixel choice of the better of the two would have (an oracle: how much the two
answers differ in kind). Needs the extras sgbm and realdata for the Middlebury pairs.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import ndimage

from ragstereo.inference.polish import occluded_mask


def edge_mask(disparity: np.ndarray, valid: np.ndarray, radius: int = 3, step: float = 1.0) -> np.ndarray:
    """(H, W) bool: valid pixels within ``radius`` px of a ground-truth disparity step over ``step`` px."""
    d = np.where(valid, disparity, 0.0)
    across = (np.abs(np.diff(d, axis=1)) > step) & valid[:, 1:] & valid[:, :-1]
    down = (np.abs(np.diff(d, axis=0)) > step) & valid[1:, :] & valid[:-1, :]
    jump = np.zeros_like(valid, dtype=bool)  # both pixels of a step
    jump[:, 1:] |= across
    jump[:, :-1] |= across
    jump[1:, :] |= down
    jump[:-1, :] |= down
    return valid & ndimage.binary_dilation(jump, np.ones((2 * radius + 1,) * 2, bool))


def textureless_mask(left: np.ndarray, valid: np.ndarray, share: float = 0.25, window: int = 9) -> np.ndarray:
    """(H, W) bool: the ``share`` of the valid pixels with the least mean gradient of the grey left image
    (H, W, 3) over a ``window`` x ``window`` window."""
    grey = left.mean(axis=2)
    texture = ndimage.uniform_filter(np.hypot(ndimage.sobel(grey, 1), ndimage.sobel(grey, 0)), window)
    low = np.zeros_like(valid)
    rows, cols = np.nonzero(valid)
    flattest = np.argsort(texture[rows, cols], kind="stable")[: round(share * rows.size)]  # ties: row order
    low[rows[flattest], cols[flattest]] = True
    return low


def region_rows(left, disparity, valid):
    """The regions as (name, mask) pairs, all valid pixels first."""
    low, edge, occ = textureless_mask(left, valid), edge_mask(disparity, valid), occluded_mask(disparity, valid)
    return [("all", valid), ("textured", valid & ~low), ("textureless", low), ("near depth edges", edge),
            ("away from depth edges", valid & ~edge), ("occluded", occ), ("visible", valid & ~occ)]


def widened(path: str, maxdisp: int):
    """The one-network model at ``path`` (or the shipped base) built with ``maxdisp`` and the same weights."""
    import copy

    import torch

    from ragstereo.core.checkpoint import load_checkpoint, model_folder
    from ragstereo.inference.api import Model
    from ragstereo.inference.model import load_stereonet
    from ragstereo.inference.shipped import shipped_base_model

    manifest, tensors = load_checkpoint(shipped_base_model() if path == "pretrained" else model_folder(path))
    if manifest["model"]["type"] != "stereonet":
        raise SystemExit(f"--maxdisp needs a one-network model, not a {manifest['model']['type']}")
    manifest = copy.deepcopy(manifest)
    manifest["model"]["config"]["maxdisp"] = maxdisp
    return Model(load_stereonet(manifest, tensors).eval(), manifest, torch.device("cpu"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="pretrained")
    parser.add_argument("--benchmark", default="middlebury-motorcycle")
    parser.add_argument("--scale", type=float, default=None, help="default: chosen per pair, as predict does")
    parser.add_argument("--maxdisp", type=int, default=None,
                        help="build a one-network model with this range from the same weights (the Matching Net's "
                             "3D convolutions slide along disparity), e.g. 72 with --scale 2")
    parser.add_argument("--no-polish", dest="polish", action="store_false", help="the network's answer as it is")
    args = parser.parse_args()

    import ragstereo
    from ragstereo.data.benchmarks import disparity_range, load_benchmark
    from ragstereo.data.dataset import load_record
    from ragstereo.inference.sgbm import sgbm_disparity

    model = ragstereo.load_model(args.model) if args.maxdisp is None else widened(args.model, args.maxdisp)
    for scene in load_benchmark(args.benchmark, progress=False):
        for record in scene.test:
            sample = load_record(record)
            left, right = (sample[k].numpy().transpose(1, 2, 0) for k in ("left", "right"))
            truth, valid = sample["disparity"].numpy(), sample["valid"].numpy().astype(bool)
            net = model.predict(left, right, scale=args.scale, polish=args.polish)
            sgbm = sgbm_disparity(left, right, disparity_range(args.benchmark, model.maxdisp))
            net_err, sgbm_err = np.abs(net - truth), np.abs(sgbm - truth)
            print(f"\n{scene.name} / {record.left.name}, {truth.shape[0]} x {truth.shape[1]}, "
                  f"network at scale {model.last.scale:.2f}{', polished' if model.last.polished else ''}")
            ours = "polished" if model.last.polished else "network"
            print(f"{'region':<24}{'pixels':>9}{ours + ' EPE':>13}{'SGBM EPE':>10}{'of the ' + ours + ' error':>23}")
            for name, mask in region_rows(left, truth, valid):
                print(f"{name:<24}{100 * mask.sum() / valid.sum():>8.1f}%{net_err[mask].mean():>13.3f}"
                      f"{sgbm_err[mask].mean():>10.3f}{100 * net_err[mask].sum() / net_err[valid].sum():>22.1f}%")
            print(f"the better of the two per pixel: {np.minimum(net_err, sgbm_err)[valid].mean():.3f} px "
                  f"(the {ours} answer better on {100 * (net_err < sgbm_err)[valid].mean():.1f} % of the pixels)")


if __name__ == "__main__":
    main()
