"""How much ``predict`` may enlarge a pair whose answer it polishes: ranked on synthetic pairs, scored on others.

    python benchmarks/bench_upscale.py [--model pretrained] [--pairs 8] [--limits 1,1.25,1.5,1.75,2,2.5]

``predict`` runs the network at the scale that brings a pair's estimated disparities to 85 % of its range,
enlarging a pair whose disparities fill less of it (:func:`ragstereo.inference.sizing.scale_for`), up to a
limit and 200,000 pixels. Enlarged, the network errs about as many of its own pixels, so fewer of the pair's
(:data:`~ragstereo.inference.sizing.MAX_UPSCALE`, 2.5, for its answer alone); polished, the answer is matched
again at the pair's own size, and whether enlarging still pays is what this measures. For each limit every pair
is answered as ``predict`` answers it (one coarse pass's estimate per pair, the scale under that limit, the
default polish), on the tuning sets of ``bench_polish.py`` (held-out synthetic pairs), and the limits are ranked
by the mean over the sets of the polished EPE divided by the one at the largest limit. Then every limit is
scored on pairs that play no part in the ranking: the embedded benchmark's test pairs (every scene) and the
Middlebury Motorcycle pair at three sizes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ragstereo
from bench_polish import SIZES, tuning_records
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.data.dataset import load_record
from ragstereo.inference.sizing import probe_scale, scale_for
from ragstereo.inference.tiling import choose_scale
from ragstereo.tasks.metrics import StereoMeter


def scored(model, records, limits: list[float]) -> dict[float, tuple[float, float, float]]:
    """Per limit: (polished EPE over ``records``, the mean scale chosen, seconds a pair)."""
    meters = {limit: StereoMeter() for limit in limits}
    scales = {limit: [] for limit in limits}
    seconds = {limit: 0.0 for limit in limits}
    for record in records:
        sample = load_record(record)
        left, right = (sample[k].permute(1, 2, 0).numpy() for k in ("left", "right"))
        pair = model._tensor(left), model._tensor(right)
        height, width = left.shape[:2]
        truth, valid = sample["disparity"].numpy(), sample["valid"].numpy()
        _, estimate = choose_scale(model.network, *pair, model.maxdisp)  # one coarse pass serves every limit
        probe = probe_scale(height, width, model.maxdisp)
        answers = {}  # limits that give the same scale share its answer
        for limit in limits:
            scale = 1.0 if estimate is None else scale_for(estimate, height, width, model.maxdisp, probe, limit)
            if scale not in answers:
                start = time.perf_counter()
                answers[scale] = (model.predict(left, right, scale=scale), time.perf_counter() - start)
            meters[limit].update(answers[scale][0], truth, valid)
            scales[limit].append(scale)
            seconds[limit] += answers[scale][1]
    return {limit: (meters[limit].result()["epe"], float(np.mean(scales[limit])), seconds[limit] / len(records))
            for limit in limits}


def table(title: str, results: dict[str, dict], limits: list[float], ranks: dict[float, float] | None = None) -> None:
    print(f"\n{title}\n")
    print("| largest enlargement | " + " | ".join(results) + (" | mean EPE / the largest limit's |" if ranks else " |"))
    print("|---" * (1 + len(results) + bool(ranks)) + "|")
    for limit in limits:
        cells = [f"{r[limit][0]:.3f} (x{r[limit][1]:.2f}, {r[limit][2]:.2f} s)" for r in results.values()]
        print(f"| {limit:g} | " + " | ".join(cells) + (f" | {ranks[limit]:.3f} |" if ranks else " |"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="pretrained")
    parser.add_argument("--pairs", type=int, default=8, help="tuning pairs per weather scene, as bench_polish.py")
    parser.add_argument("--limits", default="1,1.25,1.5,1.75,2,2.5", help="the largest enlargements compared")
    args = parser.parse_args()
    limits = sorted(float(x) for x in args.limits.split(","))
    model = ragstereo.load_model(args.model)
    tuning = {k: scored(model, v, limits) for k, v in tuning_records(args.pairs).items()}
    ranks = {limit: float(np.mean([r[limit][0] / r[limits[-1]][0] for r in tuning.values()])) for limit in limits}
    table("Tuning sets: polished EPE in px (mean scale chosen, seconds a pair)", tuning, limits, ranks)
    best = min(limits, key=ranks.get)
    print(f"\nranked first: {best:g} ({ranks[best]:.3f} of the largest limit's error)")
    held_out = {scene.name: list(scene.test) for scene in load_benchmark("synthetic-weather", preset="cpu", progress=False)}
    held_out.update({f"Motorcycle {n}": load_benchmark(b, progress=False)[0].test for n, b in SIZES.items()})
    table("Held out (not ranked on): polished EPE in px", {k: scored(model, v, limits) for k, v in held_out.items()}, limits)


if __name__ == "__main__":
    main()
