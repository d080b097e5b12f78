"""Is a reading of the MdeNAS update informative? The simulated supernet of
:mod:`ragstereo.search.simulation` (score +0.1 from all-skip to all-conv cells, noise 0.005,
18 choice points), each reading over the same seeds: on how many choice points conv ends most
probable (of 18; chance is 9) and the mean largest probability.

    python benchmarks/bench_search_simulation.py [--seeds 8]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from ragstereo.search.loop import MdenasConfig
from ragstereo.search.simulation import SimulatedSupernet, reference, simulate_seeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    args = parser.parse_args()
    seeds = range(args.seeds)
    readings = {
        "wave 1 (softmax of p, latest score, dominance)": lambda c: reference(c),
        "additive p, latest score, dominance": lambda c: replace(reference(c), rule="additive", update="all"),
        "additive p, mean score, dominance": lambda c: replace(reference(c), rule="additive", update="all",
                                                              estimator="mean"),
        "additive p, mean score, ranked by the mean (default)": lambda c: c,
        "default, 4 samples per epoch, 1 grace epoch": lambda c: replace(c, samples_per_epoch=4, grace_epochs=1),
    }
    print(f"{'reading':56s} {'epochs':>6s} {'drift':>6s} {'conv of 18':>10s} {'max p':>6s}")
    for epochs in (8, 30):
        for drift in (0.0, 0.002):
            for name, make in readings.items():
                r = simulate_seeds(make(MdenasConfig(epochs=epochs)), seeds, SimulatedSupernet(drift=drift))
                print(f"{name:56s} {epochs:6d} {drift:6.3f} {r['conv_most_probable']:10.1f} {r['max_p']:6.3f}")
    print(f"(means over {args.seeds} seeds; drift: score gained per epoch whatever is sampled)")


if __name__ == "__main__":
    main()
