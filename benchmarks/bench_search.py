"""The headroom oracle: does the genotype matter more than the seed at this budget?

    python benchmarks/bench_search.py [--preset cpu] [--scenes cloudy,rainy] [--seeds 0,1,2] [--random 6]
                                      [--search mdenas|forward] [--init pretrained] [--steps N]
    python benchmarks/bench_search.py --from-log oracle.log   # the summary of what a (partial) run printed

On each scene and seed, the search derives a genotype from the pretrained weight pool (the preset's
search, ``--search`` picks the method); then the base genotype, the derived one and ``--random``
random genotypes (the search's skip cap; the same ones at every seed) are each built from the same
pool (``pool.subnet(genotype)``: one source, no mixing), trained the scene's budget (the preset's
steps, ``--steps`` to shorten it) with the same seed, and scored on the scene's test pairs. The
table gives each genotype's test EPE per seed; below it, per scene, the spread of the genotypes'
means (their range and standard deviation) against the seed spread (the mean over genotypes of
each one's standard deviation over seeds), and the derived and best genotypes against the base,
paired over seeds. A genotype effect smaller than the seed spread means the search has nothing to
find at this budget.
"""

from __future__ import annotations

import argparse
import random
import re
import statistics
import time
from dataclasses import replace

import torch

from ragstereo.continual.presets import get_preset
from ragstereo.core.stats import verdict
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.inference.pretrained import resolve_initialisation
from ragstereo.nn.genotype import BASE_GENOTYPE, random_genotype
from ragstereo.nn.network import StereoNet, count_parameters
from ragstereo.search.cells import search_cells
from ragstereo.train.trainer import TrainTarget, evaluate, fit


def train_and_score(pool: StereoNet, genotype, scene, train, device, seed: int) -> dict:
    """The genotype's network from the pool, trained on the scene, and its test scores."""
    torch.manual_seed(seed)
    net = pool.subnet(genotype)
    fit(TrainTarget(net), scene.train, [], train, device=device, seed=seed, progress=False)
    test = evaluate(net, scene.test, device, progress=False, module=net)
    return {"epe": test["epe"], "d1": test["d1"], "params": count_parameters(net)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--benchmark", default="synthetic-weather")
    parser.add_argument("--scenes", default="cloudy,rainy")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--random", type=int, default=6)
    parser.add_argument("--search", choices=["mdenas", "forward"], default=None, help="default: the preset's")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--init", default="pretrained", help="pretrained (default), pretrained:NAME or a pretrain folder")
    parser.add_argument("--from-log", help="only summarise what an earlier run printed (a partial run's log too)")
    args = parser.parse_args()
    if args.from_log:
        print_summary(table_from_log(args.from_log))
        return
    preset = get_preset(args.preset)
    search = replace(preset.search, method=args.search) if args.search else preset.search
    init = resolve_initialisation(args.init, preset.net)
    if init is None or init.supernet is None or not init.pool:
        raise SystemExit(f"--init {args.init}: the oracle needs a pretrained weight pool")
    train = replace(preset.train, steps=args.steps) if args.steps else preset.train
    seeds = [int(s) for s in args.seeds.split(",")]
    device = torch.device("cpu")
    rng = random.Random(0)
    randoms = [(f"random {k}", random_genotype(rng, search.max_skip)) for k in range(args.random)]
    table: dict[str, dict[str, dict[int, float]]] = {}
    for scene_name in args.scenes.split(","):
        rows = table.setdefault(scene_name, {})
        for seed in seeds:
            scene = next(s for s in load_benchmark(args.benchmark, preset=args.preset, seed=seed, progress=False)
                         if s.name == scene_name)
            start = time.perf_counter()
            torch.manual_seed(seed)
            derived, _, _ = search_cells(scene.train, scene.val, preset.net, train, search, device, seed * 1000,
                                         progress=False, start=init.supernet)
            print(f"{scene_name} seed {seed}: {search.method} search {time.perf_counter() - start:.0f} s, derived "
                  f"{'the base' if derived == BASE_GENOTYPE else derived.to_json()}", flush=True)
            for name, genotype in [("base", BASE_GENOTYPE), ("derived", derived)] + randoms:
                t0 = time.perf_counter()
                result = train_and_score(init.supernet, genotype, scene, train, device, seed)
                rows.setdefault(name, {})[seed] = result["epe"]
                print(f"  {name}: test EPE {result['epe']:.3f} ({result['params']:,} parameters, "
                      f"{time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"\n{args.benchmark}, preset {args.preset}, {search.method} search, {train.steps} steps per genotype, "
          f"from {init.describe()['folder']}, seeds {args.seeds}")
    print_summary(table, seeds)


LINE = re.compile(r"^(\w[\w-]*) seed (\d+): |^  (base|derived|random \d+): test EPE ([\d.]+)")


def table_from_log(path: str) -> dict[str, dict[str, dict[int, float]]]:
    """The table a run of this script printed as it went (a partial run's too): scene -> genotype -> seed -> EPE."""
    table: dict[str, dict[str, dict[int, float]]] = {}
    scene = seed = None
    for line in open(path):
        match = LINE.match(line)
        if match and match.group(1):
            scene, seed = match.group(1), int(match.group(2))
        elif match and scene is not None:
            table.setdefault(scene, {}).setdefault(match.group(3), {})[seed] = float(match.group(4))
    return table


def print_summary(table: dict[str, dict[str, dict[int, float]]], seeds: list[int] | None = None) -> None:
    """Per scene: each genotype's EPE per seed, the genotypes' spread against the seed spread, and the derived
    and best genotypes against the base, paired over seeds. A scene's seeds are those every genotype has."""
    for scene_name, rows in table.items():
        shared = sorted(set.intersection(*(set(v) for v in rows.values())))
        scene_seeds = [s for s in (seeds or shared) if s in shared]
        rows = {name: per_seed for name, per_seed in rows.items() if all(s in per_seed for s in scene_seeds)}
        if not scene_seeds or len(rows) < 2:
            print(f"\n{scene_name}: not enough finished genotypes to compare")
            continue
        print(f"\n{scene_name}\n{'genotype':12s} " + " ".join(f"{'seed ' + str(s):>8s}" for s in scene_seeds)
              + f" {'mean':>8s}")
        for name, per_seed in rows.items():
            values = [per_seed[s] for s in scene_seeds]
            print(f"{name:12s} " + " ".join(f"{v:8.3f}" for v in values) + f" {statistics.mean(values):8.3f}")
        means = {name: statistics.mean(per_seed[s] for s in scene_seeds) for name, per_seed in rows.items()}
        seed_spread = statistics.mean(statistics.stdev(per_seed[s] for s in scene_seeds) for per_seed in rows.values()) \
            if len(scene_seeds) > 1 else float("nan")
        print(f"genotypes' means: range {max(means.values()) - min(means.values()):.3f} px, std "
              f"{statistics.stdev(means.values()):.3f} px; seed spread (mean std over seeds) {seed_spread:.3f} px")
        best = min((n for n in rows if n != "base"), key=means.get)
        for name in dict.fromkeys(["derived", best]):
            if name not in rows:
                continue
            test = verdict({s: rows[name][s] for s in scene_seeds}, {s: rows["base"][s] for s in scene_seeds})
            p = "n/a" if test["p"] is None else f"{test['p']:.3f}"
            print(f"{name} - base: {test['mean_diff']:+.3f} px (p {p}, {test['verdict']})")

if __name__ == "__main__":
    main()
