"""Tune predict's polish (local census matching around the network's answer) on synthetic pairs, score it on a real one.

    python benchmarks/bench_polish.py [--model pretrained] [--pairs 8] [--top 5]

The polish (:mod:`ragstereo.inference.polish`) has thirteen settings. This runs the model as ``predict`` does
(its own scale per pair, no polish) on held-out synthetic pairs: the first ``--pairs`` training pairs of
every scene of the embedded benchmark (synthetic-weather, cpu render, as ``bench_sgbm.py`` tunes SGBM) and up
to ``4 * --pairs`` validation pairs of synthetic-photo-planes (the base's last pretraining source, pairs it
never trained on; it has 10). It grid-searches the settings there, ranking them by the mean over the five sets
of the polished EPE divided by the network's own, in five stages: whether SGBM's answer competes and the local
search's four settings, without the propagation, the occlusion fill and the median; then the propagation's hops
and window (one round) with the first stage's best; then the occlusion fill with the second's; then the
propagation's rounds and the weighted median with the third's; then the guided filter's eps with the fourth's.
Only then it scores the best few and the defaults on the Middlebury Motorcycle pair at quarter, half and full
size beside the network alone and SGBM (``ragstereo sgbm``'s settings), and last what the network brings:
every set polished from SGBM's answer in place of the network's. Motorcycle plays no part in the
ranking but for one choice made with it in view: the occlusion fill from the polished answer's own geometry is
left out of stage 3's grid, because the synthetic pairs picked it (grown by 2 px) in an earlier search and it
erased the bike's spokes and cables, structures a few px thin that the procedural scenes lack (docs/results.md,
"Polishing the network's answer").
"""

from __future__ import annotations

import argparse
import itertools
import time
from dataclasses import asdict, replace

import numpy as np
import torch

import ragstereo
from ragstereo.data.benchmarks import disparity_range, load_benchmark, synthetic_root
from ragstereo.data.dataset import load_record
from ragstereo.inference.polish import PolishSettings, classical_answer, polish
from ragstereo.inference.sgbm import fill_gaps, sgbm_disparity
from ragstereo.inference.tiling import choose_scale
from ragstereo.tasks.metrics import StereoMeter

GRID = {"sgbm": (False, True), "search": (3, 4), "window": (5, 7, 9), "census": (3, 4), "softness": (0.015, 0.03), "eps": (0.01,)}
# Two earlier grids ranked the largest they held first (search 4 of 2-4 and census 4 of 2-4; then search 6 of 3-6 and
# census 5 of 3-5, tuning score 0.895 against 0.915 for search 4 and census 4): each step up costs about 1.5x the
# time, and the polish is held to about 0.2 s without propagation for a 370 x 250 pair (predict's budget is 3 s with
# the network); eps 0.001-0.03 moved the tuning score by under 0.2 %.
PROPAGATION = {"hops": ((), (2,), (2, 4), (3, 6), (2, 4, 8), (2, 4, 8, 16)), "hop_window": (3, 5, 7, 9)}
OCCLUSION = {"occlusion": ("none", "network", "sgbm"), "occlusion_grow": (0, 1, 2)}  # not "polished": see the docstring
FINISH = {"rounds": (1, 2), "median": (2, 3, 4), "median_sigma": (0.05, 0.1, 0.2)}  # more rounds or a wider
# median would take predict past 3 s at 370 x 250
EPS = {"eps": (0.0003, 0.001, 0.003, 0.01)}
SIZES = {"quarter": "middlebury-motorcycle-quarter", "half": "middlebury-motorcycle", "full": "middlebury-motorcycle-full"}
PHOTO = ("synthetic-photo-planes", 3, 2000)  # the shipped base's last stage: its benchmark, seed and pairs


def tuning_records(pairs: int) -> dict[str, list]:
    """The held-out synthetic records that tune, by set: the first ``pairs`` training pairs of every weather
    scene and up to ``4 * pairs`` photo-planes validation pairs."""
    name, seed, count = PHOTO
    photo = load_benchmark(name, synthetic_root(name, "cpu", seed, count), "cpu", seed, progress=False)[0]
    sets = {"photo-planes val": list(photo.val)[: 4 * pairs]}
    for scene in load_benchmark("synthetic-weather", preset="cpu", progress=False):
        sets[f"{scene.name} train"] = list(scene.train)[:pairs]
    return sets


def answered(model, records, most: float | None = None) -> list[tuple]:
    """(left, right, the network's disparity, truth, valid) per record, the network run as predict runs it
    with ``--no-polish`` (its own scale, enlarging at most ``MAX_UPSCALE``), or enlarging at most ``most``."""
    pairs = []
    for record in records:
        sample = load_record(record)
        left, right = (sample[k].permute(1, 2, 0).numpy() for k in ("left", "right"))
        scale = None
        if most is not None:
            with torch.inference_mode():
                scale, _ = choose_scale(model.network, model._tensor(left), model._tensor(right), model.maxdisp, most)
        pairs.append((left, right, model.predict(left, right, scale=scale, polish=False), sample["disparity"].numpy(),
                      sample["valid"].numpy()))
    return pairs


def score(pairs, settings: PolishSettings | None) -> dict:
    """EPE and D1 over ``pairs`` of the network's answers, polished with ``settings`` (None: as they are)."""
    meter = StereoMeter()
    for left, right, disp, truth, valid in pairs:
        meter.update(disp if settings is None else polish(left, right, disp, settings), truth, valid)
    return meter.result()


def grid(axes: dict, start: PolishSettings) -> list[PolishSettings]:
    """``start`` with every combination of the values of ``axes``."""
    return [replace(start, **dict(zip(axes, values))) for values in itertools.product(*axes.values())]


def ranked(sets: dict, raw: dict, candidates: list[PolishSettings]) -> list[tuple]:
    """(mean polished / network EPE over the sets, EPE per set, settings), best first."""
    rows = []
    for settings in candidates:
        epes = {k: score(v, settings)["epe"] for k, v in sets.items()}
        rows.append((float(np.mean([epes[k] / raw[k] for k in sets])), epes, settings))
    return sorted(rows, key=lambda row: row[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="pretrained")
    parser.add_argument("--pairs", type=int, default=8, help="training pairs per weather scene that tune; four "
                        "times as many photo-planes validation pairs (default 8)")
    parser.add_argument("--top", type=int, default=5, help="settings shown and scored on Motorcycle")
    args = parser.parse_args()
    model = ragstereo.load_model(args.model)
    sets = {k: answered(model, v) for k, v in tuning_records(args.pairs).items()}
    raw = {k: score(v, None)["epe"] for k, v in sets.items()}
    print(f"tuning on {', '.join(f'{len(v)} {k}' for k, v in sets.items())} pairs; the network alone: "
          + ", ".join(f"{k} {e:.3f} px" for k, e in raw.items()))
    start = time.perf_counter()
    first = ranked(sets, raw, grid(GRID, PolishSettings(hops=(), occlusion="none", rounds=1, median=0)))
    print(f"stage 1, {len(first)} settings without propagation, searched in {time.perf_counter() - start:.0f} s; "
          f"best {first[0][0]:.3f}: {asdict(first[0][2])}")
    second = ranked(sets, raw, grid(PROPAGATION, first[0][2]))
    print(f"stage 2, {len(second)} propagations, in {time.perf_counter() - start:.0f} s in all; best "
          f"{second[0][0]:.3f}: hops {second[0][2].hops}, window {second[0][2].hop_window}")
    third = ranked(sets, raw, grid(OCCLUSION, second[0][2]))
    print(f"stage 3, {len(third)} occlusion fills, in {time.perf_counter() - start:.0f} s in all; best "
          f"{third[0][0]:.3f}: {third[0][2].occlusion} / {third[0][2].occlusion_grow}")
    fourth = ranked(sets, raw, grid(FINISH, third[0][2]))
    print(f"stage 4, {len(fourth)} rounds and medians, in {time.perf_counter() - start:.0f} s in all; best {fourth[0][0]:.3f}: rounds "
          f"{fourth[0][2].rounds}, median {fourth[0][2].median}, {fourth[0][2].median_sigma:g}")
    both = ranked(sets, raw, grid(EPS, fourth[0][2]))
    print(f"stage 5, {len(both)} guided filter eps, in {time.perf_counter() - start:.0f} s in all")
    default = PolishSettings()
    if all(row[2] != default for row in both):  # the defaults were tuned on another grid: score them too
        both = sorted(both + ranked(sets, raw, [default]), key=lambda row: row[0])
    real = {size: answered(model, load_benchmark(b, progress=False)[0].test) for size, b in SIZES.items()}
    rows = [(f"tuned #{k + 1}", *row) for k, row in enumerate(both[: args.top])]
    rows += [("stage 1's best, no propagation", *first[0]), ("stage 2's best, no occlusion fill", *second[0]),
             ("stage 3's best, one round, no median", *third[0]), ("stage 4's best, eps 0.01", *fourth[0]),
             ("default", *next(r for r in both if r[2] == default))]
    print("| settings | SGBM's answer | search | window | eps | census | softness | hops / window | occlusions / grown | rounds / median, its sigma | "
          "tuning EPE / network's | "
          + " | ".join(f"Motorcycle {n} EPE / D1" for n in SIZES) + " |")
    print("|---" * (11 + len(SIZES)) + "|")
    lines = [("the network alone", None, "1.000")] + [(label, s, f"{ratio:.3f}") for label, ratio, _, s in rows]
    for label, s, ratio in lines:
        motor = [score(pairs, s) for pairs in real.values()]
        cells = ["-"] * 9 if s is None else ["competes" if s.sgbm else "-", s.search, s.window, f"{s.eps:g}", s.census, f"{s.softness:g}",
                                             f"{','.join(map(str, s.hops)) or 'none'} / {s.hop_window}",
                                             f"{s.occlusion} / {s.occlusion_grow}", f"{s.rounds} / {s.median}, {s.median_sigma:g}"]
        print(f"| {label} | " + " | ".join(map(str, cells)) + f" | {ratio} | "
              + " | ".join(f"{m['epe']:.3f} / {100 * m['d1']:.2f} %" for m in motor) + " |")
    sgbm = []
    for size, b in SIZES.items():
        meter = StereoMeter()
        for left, right, _, truth, valid in real[size]:
            meter.update(sgbm_disparity(left, right, disparity_range(b, model.maxdisp)), truth, valid)
        sgbm.append(meter.result())
    print("| SGBM (ragstereo sgbm) | - | - | - | - | - | - | - | - | - | - | " + " | ".join(f"{m['epe']:.3f} / {100 * m['d1']:.2f} %"
                                                                   for m in sgbm) + " |")
    print("tuned #1:", asdict(both[0][2]), "; default:", asdict(default))
    # what the network brings: SGBM's own answer (gaps filled) in its place, alone and polished with the defaults
    print("| answer polished, EPE | " + " | ".join([*sets, *(f"Motorcycle {n}" for n in SIZES)]) + " |")
    print("|---" * (1 + len(sets) + len(SIZES)) + "|")
    every = [*sets.values(), *real.values()]
    for label, pairs, s in (("the network's, with SGBM's competing (default)", every, default),
                            ("the network's alone (sgbm=False)", every, replace(default, sgbm=False)),
                            ("SGBM's, not polished", [in_place_of_network(p) for p in every], None),
                            ("SGBM's alone", [in_place_of_network(p) for p in every], default)):
        print(f"| {label} | " + " | ".join(f"{score(p, s)['epe']:.3f}" for p in pairs) + " |")


def in_place_of_network(pairs) -> list[tuple]:
    """``pairs`` with SGBM's answer (over the range the polish gives it, gaps filled) instead of the network's."""
    out = []
    for left, right, disp, truth, valid in pairs:
        raw = classical_answer(left, right, disp)
        out.append((left, right, fill_gaps(raw, raw > 0), truth, valid))
    return out


if __name__ == "__main__":
    main()
