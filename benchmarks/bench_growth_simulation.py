"""Do growth's factors act at a budget? The growth choice in miniature, in seconds.

    python benchmarks/bench_growth_simulation.py [--seeds 32] [--cost 0.004]

The simulated growth of :mod:`ragstereo.search.simulation` (13 layers of 46 k parameters, one old and
one new unit each; reusing a layer costs ``--cost`` D1 on average, spread from 0 to twice it; the
validation noise 0.005) runs the cpu preset's growth (8 epochs, 1 of grace, 4 samples each: 28 updates
of every layer) with one factor of the paper's study changed at a time, under each reading of c0
(``literal``, ``relative`` to the paper's 360 updates) and of the target phi (``open`` as equation 9 is
written, ``cap``). It prints the mean share of layers the kept path reuses (ARR of this world) over the
seeds. A factor acts where its row's values differ; the paper's direction is: c0 up -> ARR down, gamma
up -> ARR up, phi up -> ARR up, error < linear < reuse.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from statistics import mean

from ragstereo.continual.presets import get_preset
from ragstereo.search.simulation import SimulatedGrowth, simulate_growth

FACTORS = {"c0": (0.0, 10.0, 20.0), "gamma": (1.0, 2.0, 5.0), "phi_ratio": (1 / 3, 0.5, 1.0),
           "score": ("error", "linear", "reuse")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--cost", type=float, default=SimulatedGrowth.cost)
    args = parser.parse_args()
    growth, world = get_preset("cpu").growth, SimulatedGrowth(cost=args.cost)
    print(f"cpu growth: {growth.updates} updates per layer; world: {world}; {args.seeds} seeds")
    print("| c0 reading | target | factor | " + " | ".join(f"value {k + 1}" for k in range(3)) + " |")
    print("|---|---|---|---|---|---|")
    for budget in ("literal", "relative"):
        for target in ("open", "cap"):
            for name, values in FACTORS.items():
                arr = [mean(simulate_growth(replace(growth, budget=budget, target=target, **{name: v}), world, s)
                            for s in range(args.seeds)) for v in values]
                cells = [f"{v if isinstance(v, str) else round(v, 3)}: {100 * a:.1f} %" for v, a in zip(values, arr)]
                print(f"| {budget} | {target} | {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
