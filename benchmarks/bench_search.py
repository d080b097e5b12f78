"""Is the cell search informative? The derived genotype against the base one and random ones.

    python benchmarks/bench_search.py [--preset cpu] [--scene cloudy] [--random 4] [--seed 0] [--steps N]
                                      [--init scratch|pretrained|DIR]

On one scene of the benchmark, RAG's cell search derives a genotype (the preset's search
settings). Then the derived genotype, the base genotype and ``--random`` random genotypes
(each node: two distinct inputs and an op per edge, drawn uniformly) are each trained the same
way from the same initial seed (the preset's training, ``--steps`` to shorten it) and scored on
the scene's validation and test pairs. A last row trains the derived genotype from the supernet's
weights, as RAG does. The table ranks every genotype by validation EPE; a search that does not
beat the median random genotype is not working.

From a pretrained start (``--init``, as ``run``'s) the search starts from the pretrained supernet,
the base genotype from the pretrained base network, and every other genotype from the pretrained
supernet's weights of its ops with what it shares with the base network from the base (RAG's
inheritance without the search's training); the last row is RAG's: the searched supernet, then
the base where shared.
"""

from __future__ import annotations

import argparse
import random
import statistics
import time
from dataclasses import replace

import torch

from ragstereo.data.benchmarks import load_benchmark
from ragstereo.models import resolve_initialisation
from ragstereo.nn.cell import inherit_shared, inherit_weights
from ragstereo.nn.genotype import BASE_GENOTYPE, random_genotype, skip_count
from ragstereo.nn.network import StereoNet, count_parameters
from ragstereo.nn.ops import PARTS
from ragstereo.presets import get_preset
from ragstereo.search.cells import search_cells
from ragstereo.training import TrainTarget, evaluate, fit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--benchmark", default="synthetic-weather")
    parser.add_argument("--scene", default=None, help="scene name (default: the first)")
    parser.add_argument("--random", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--init", default="scratch", help="scratch (default), pretrained[:NAME] or a pretrain folder")
    args = parser.parse_args()
    preset = get_preset(args.preset)
    init = resolve_initialisation(args.init, preset.net)
    train = replace(preset.train, steps=args.steps) if args.steps else preset.train
    stream = load_benchmark(args.benchmark, preset=args.preset, seed=args.seed, progress=False)
    scene = next((s for s in stream if s.name == args.scene), stream[0]) if args.scene else stream[0]
    device = torch.device("cpu")
    start = time.perf_counter()
    derived, _, supernet = search_cells(scene.train, scene.val, preset.net, train, preset.search, device,
                                        args.seed * 1000, progress=False, start=init.supernet if init else None)
    print(f"search on {scene.name}: {time.perf_counter() - start:.0f} s; derived {derived.to_json()}")
    rng = random.Random(args.seed)
    candidates = [("derived", derived), ("base", BASE_GENOTYPE)] + \
        [(f"random {k}", random_genotype(rng, preset.search.max_skip)) for k in range(args.random)]
    rows = []
    for name, genotype in candidates + [("derived, inherited", derived)]:
        torch.manual_seed(args.seed)
        net = StereoNet(preset.net, genotype).to(device)
        for layer, unit in net.units.items():
            if name == "derived, inherited":
                inherit_weights(unit, supernet.units[layer])
            elif init is not None and init.supernet is not None:
                inherit_weights(unit, init.supernet.units[layer])
            if init is not None and (init.supernet is not None or name == "base"):
                inherit_shared(unit, init.base.units[layer])
        t0 = time.perf_counter()
        fit(TrainTarget(net), scene.train, [], train, device=device, seed=args.seed, progress=False)
        val = evaluate(net, scene.val, device, progress=False, module=net)
        test = evaluate(net, scene.test, device, progress=False, module=net)
        rows.append((name, sum(skip_count(genotype, part) for part in PARTS), count_parameters(net), val["epe"], test["epe"], test["d1"],
                     time.perf_counter() - t0))
        print(f"  {name}: val EPE {val['epe']:.3f}, test EPE {test['epe']:.3f} ({rows[-1][-1]:.0f} s)", flush=True)
    ranked = sorted(rows[: len(candidates)], key=lambda r: r[3])
    start_of = init.describe()["folder"] if init else "scratch"
    print(f"\n{scene.name}, preset {args.preset}, seed {args.seed}, {train.steps} training steps per genotype, "
          f"from {start_of}")
    print(f"{'genotype':20s} {'skips':>5s} {'params':>8s} {'val EPE':>8s} {'test EPE':>8s} {'test D1 %':>9s} {'rank':>4s}")
    for r in rows:
        rank = next((k + 1 for k, x in enumerate(ranked) if x is r), None)
        print(f"{r[0]:20s} {r[1]:5d} {r[2]:8,d} {r[3]:8.3f} {r[4]:8.3f} {100 * r[5]:9.2f} {rank or '':>4}")
    randoms = [r[4] for r in rows if r[0].startswith("random")]
    if randoms:
        print(f"median random test EPE {statistics.median(randoms):.3f}; derived {rows[0][4]:.3f}; "
              f"base {rows[1][4]:.3f}")


if __name__ == "__main__":
    main()
