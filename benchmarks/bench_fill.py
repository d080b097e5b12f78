"""How the polish fills the pixels the right view does not see: ranked on synthetic pairs, scored on others.

    python benchmarks/bench_fill.py [--model pretrained] [--pairs 8] [--margins 1,2,3,4,6,8] [--reaches 16,32,48]
                                    [--passes 1,2]

Step 5 of the polish (:mod:`ragstereo.inference.polish`) gives each pixel SGBM rejects (grown by a px) an answer
from the seen pixels around it: the farther of the nearest two along its row (``fill`` "row", the KITTI devkit's
background fill), or the nearest of the nearest four (left, right, and up to ``fill_reach`` px above and below)
under which it stays hidden, at least ``fill_margin`` px farther than the disparity at which a seen pixel to its
right would cover it (``fill`` "hidden"). Every pair is answered as ``predict`` answers it (its own scale, up to
the polished answer's upscale limit), then polished with each fill, every other setting as it is. The fills are
ranked by the mean over ``bench_polish.py``'s tuning sets (held-out synthetic pairs) of the polished EPE divided
by the row fill's, then scored on pairs the ranking never saw: the embedded benchmark's test pairs (every
scene) and the Middlebury Motorcycle pair at three sizes. ``--passes`` scores every fill at each number of the
polish's passes given too (the default's always among them; the ratio is to the row fill at the default's).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

import ragstereo
from bench_polish import SIZES, answered, in_place_of_network, score, tuning_records
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.inference.polish import PolishSettings
from ragstereo.inference.sizing import upscale_limit

POLISHED = upscale_limit(True)  # pairs answered at the scale predict polishes from


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="pretrained")
    parser.add_argument("--pairs", type=int, default=8, help="training pairs per weather scene that tune (default 8)")
    parser.add_argument("--margins", default="1,2,3,4,6,8", help="the hidden fill's margins tried (px)")
    parser.add_argument("--reaches", default="16,32,48", help="the hidden fill's reaches along a column tried (px)")
    parser.add_argument("--passes", default="", help="the polish's passes tried besides the default's")
    args = parser.parse_args()
    model = ragstereo.load_model(args.model)
    start = time.perf_counter()
    tuning = {k: answered(model, v, POLISHED) for k, v in tuning_records(args.pairs).items()}
    held = {f"{scene.name} test": answered(model, list(scene.test), POLISHED)
            for scene in load_benchmark("synthetic-weather", preset="cpu", progress=False)}
    held |= {f"Motorcycle {size}": answered(model, load_benchmark(name, progress=False)[0].test, POLISHED) for size, name in SIZES.items()}
    print(f"answered {sum(map(len, tuning.values()))} tuning and {sum(map(len, held.values()))} held-out pairs in "
          f"{time.perf_counter() - start:.0f} s")
    base = PolishSettings()
    margins, reaches = [float(m) for m in args.margins.split(",")], [int(r) for r in args.reaches.split(",")]
    fills = []
    for passes in sorted({base.passes, *(int(p) for p in args.passes.split(",") if p)}):
        at, label = replace(base, passes=passes), f", {passes} pass{'es' if passes > 1 else ''}"
        fills += [("row" + label, replace(at, fill="row"))]
        fills += [(f"hidden, margin {m:g}, reach {r}{label}", replace(at, fill="hidden", fill_margin=m, fill_reach=r))
                  for r in reaches for m in margins]
    rows = []
    for name, settings in fills:
        rows.append((name, settings, {k: score(v, settings)["epe"] for k, v in (tuning | held).items()}))
    row_settings = replace(base, fill="row")
    row_fill = next(epes for _, settings, epes in rows if settings == row_settings)
    ratio = lambda epes: float(np.mean([epes[k] / row_fill[k] for k in tuning]))
    rows.sort(key=lambda row: ratio(row[2]))
    default = next(name for name, settings, _ in rows if settings == base)
    row_name = next(name for name, settings, _ in rows if settings == row_settings)
    print(f"\nranked on the tuning sets (mean polished EPE over the row fill's; the default is {default}):\n")
    print("| fill | tuning score | " + " | ".join(tuning) + " | " + " | ".join(held) + " |")
    print("|---" * (2 + len(tuning) + len(held)) + "|")
    for name, _, epes in rows:
        print(f"| {name} | {ratio(epes):.4f} | " + " | ".join(f"{epes[k]:.3f}" for k in (*tuning, *held)) + " |")
    print("\nSGBM's answer (gaps filled) polished in place of the network's, Motorcycle:\n")
    print("| fill | " + " | ".join(SIZES) + " |\n" + "|---" * (1 + len(SIZES)) + "|")
    for name, settings in ((row_name, row_settings), (default, base)):
        print(f"| {name} | " + " | ".join(f"{score(in_place_of_network(held[f'Motorcycle {size}']), settings)['epe']:.3f}"
                                       for size in SIZES) + " |")
    print(f"\n{time.perf_counter() - start:.0f} s in all")


if __name__ == "__main__":
    main()
