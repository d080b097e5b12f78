"""Tune the classical row: OpenCV SGBM's settings chosen on procedural pairs, scored on a real one.

    python benchmarks/bench_sgbm.py [--pairs 8] [--seed 0] [--top 8]

A learned method is only as convincing as the classical method it beats. This grid-searches
SGBM's block, smoothness penalties (per channel and block pixel, as OpenCV documents them),
colour or grey matching, uniqueness margin, speckle filtering and mode on the first ``--pairs``
training pairs of every scene of the embedded benchmark (synthetic-weather, cpu render), ranks
the settings by mean EPE there, and only then scores the best few, the default settings and the
ones used before on the Middlebury Motorcycle pair at quarter, half and full size (disparities up
to 15, 30 and 60 px). Motorcycle plays no part in the ranking; the last row, the grid's best on
Motorcycle at half size, says how far any setting could go on that pair.
"""

from __future__ import annotations

import argparse
import itertools
import time
from dataclasses import asdict

import numpy as np

from ragstereo.continual.presets import get_preset
from ragstereo.data.benchmarks import disparity_range, load_benchmark
from ragstereo.data.dataset import load_record
from ragstereo.inference.sgbm import SgbmSettings, sgbm_disparity
from ragstereo.tasks.metrics import StereoMeter

GRID = {"block": (3, 5, 7, 9), "p1": (4.0, 8.0, 16.0), "ratio": (4.0, 8.0, 16.0), "colour": (False, True),
        "uniqueness": (10, 15), "speckle_window": (0, 100), "mode": ("3way",)}  # hh: never in the top 8 of a
# first grid (block 3-7, p1 2-8, ratio 4-8, uniqueness 5-15), whose best sat at p1 8, ratio 8
BEFORE = SgbmSettings(pad_left=False)  # and the range of the cpu preset's network, as the commands had it
MAXDISP = get_preset("cpu").net.maxdisp
SIZES = {"quarter": "middlebury-motorcycle-quarter", "half": "middlebury-motorcycle", "full": "middlebury-motorcycle-full"}
TUNING = "synthetic-weather"


def loaded(records) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """(left, right, disparity, valid) per record, read once."""
    pairs = []
    for record in records:
        sample = load_record(record)
        pairs.append((sample["left"].permute(1, 2, 0).numpy(), sample["right"].permute(1, 2, 0).numpy(),
                      sample["disparity"].numpy(), sample["valid"].numpy()))
    return pairs


def scored(settings: SgbmSettings, pairs, max_disp: int) -> dict:
    """Mean EPE and D1 of ``settings`` over ``pairs``, searching disparities up to ``max_disp``."""
    meter = StereoMeter()
    for left, right, disparity, valid in pairs:
        meter.update(sgbm_disparity(left, right, max_disp, settings=settings), disparity, valid)
    return meter.result()


def grid() -> list[SgbmSettings]:
    keys = list(GRID)
    out = []
    for values in itertools.product(*GRID.values()):
        v = dict(zip(keys, values))
        ratio = v.pop("ratio")
        out.append(SgbmSettings(**v, p2=v["p1"] * ratio))
    return out


def motorcycle_pairs() -> dict[str, tuple[list, int]]:
    """Per size: the pair and its benchmark's disparity range."""
    return {size: (loaded(load_benchmark(name, progress=False)[0].test), disparity_range(name, MAXDISP))
            for size, name in SIZES.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=8, help="training pairs per scene that tune (default 8)")
    parser.add_argument("--seed", type=int, default=0, help="the rendering of the procedural benchmark")
    parser.add_argument("--top", type=int, default=8, help="settings shown and scored on Motorcycle")
    args = parser.parse_args()
    stream = load_benchmark(TUNING, preset="cpu", seed=args.seed, progress=False)
    tuning = loaded([r for scene in stream for r in list(scene.train)[: args.pairs]])
    span = disparity_range(TUNING, MAXDISP)
    print(f"tuning on {len(tuning)} training pairs of {TUNING} (cpu render, seed {args.seed}, range {span} px), "
          f"{len(grid())} settings")
    start = time.perf_counter()
    ranked = sorted(((scored(s, tuning, span), s) for s in grid()), key=lambda row: row[0]["epe"])
    print(f"grid searched in {time.perf_counter() - start:.0f} s")
    real = motorcycle_pairs()
    oracle = min(grid(), key=lambda s: scored(s, *real["half"])["epe"])
    rows = [(f"tuned #{k + 1}", r, s, None) for k, (r, s) in enumerate(ranked[: args.top])]
    rows += [("default (OpenCV's documented penalties)", scored(SgbmSettings(), tuning, span), SgbmSettings(), None),
             ("before (unpadded, the network's range)", scored(BEFORE, tuning, MAXDISP), BEFORE, MAXDISP),
             ("best on Motorcycle half (an oracle, not a fair row)", scored(oracle, tuning, span), oracle, None)]
    print("| settings | block | p1 / p2 | colour | uniq. | speckle | mode | tuning EPE (px) | tuning D1 (%) | "
          + " | ".join(f"Motorcycle {n} EPE / D1" for n in SIZES) + " |")
    print("|---" * (9 + len(SIZES)) + "|")
    for label, result, s, max_disp in rows:
        motor = [scored(s, pairs, max_disp or size_span) for pairs, size_span in real.values()]
        print(f"| {label} | {s.block} | {s.p1:g} / {s.p2:g} | {'rgb' if s.colour else 'grey'} | {s.uniqueness} | "
              f"{s.speckle_window} | {s.mode}{'' if s.pad_left else ', no padding'} | {result['epe']:.3f} | "
              f"{100 * result['d1']:.2f} | " + " | ".join(f"{m['epe']:.3f} / {100 * m['d1']:.2f} %" for m in motor)
              + " |")
    print("tuned #1:", asdict(ranked[0][1]))


if __name__ == "__main__":
    main()
