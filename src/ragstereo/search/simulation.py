"""A simulated supernet to check that a search reading is informative, in milliseconds.

The supernet's validation score of a sample is ``signal`` times the share of choice points
that chose candidate 0 (conv), plus Gaussian noise, plus ``drift`` per epoch (the supernet
improves while it trains, so later samples score higher whatever they are). An informative
search ends with candidate 0 most probable on most choice points and probabilities clearly off
uniform. ``benchmarks/bench_search_simulation.py`` prints the readings side by side.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from statistics import mean

import torch

from ragstereo.search.loop import MdenasConfig, run_mdenas


@dataclass(frozen=True)
class SimulatedSupernet:
    choice_points: int = 18       # the 9 edges of each of the two cell types
    candidates: int = 2           # conv, skip
    signal: float = 0.1           # score of all-conv minus all-skip
    noise: float = 0.005          # standard deviation of one validation
    drift: float = 0.0            # score gained per epoch of training, whatever is sampled


def simulate(config: MdenasConfig, supernet: SimulatedSupernet = SimulatedSupernet(), seed: int = 0) -> dict:
    """One search on the simulated supernet: how many choice points end on conv, and the largest p."""
    search = config.new_search([supernet.candidates] * supernet.choice_points, torch.Generator().manual_seed(seed))
    noise = torch.Generator().manual_seed(10_000 + seed)
    state = {"sample": None, "epoch": 0}

    def apply(sample):
        state["sample"] = sample

    def train(sample, epoch):
        state["epoch"] = epoch

    def score(sample):
        share = sum(k == 0 for k in sample) / len(sample)
        value = supernet.signal * share + supernet.noise * float(torch.randn(1, generator=noise))
        return value + supernet.drift * state["epoch"], {}

    run_mdenas(search, config, apply, train, score)
    return {"conv_most_probable": sum(int(torch.argmax(p)) == 0 for p in search.probs),
            "max_p": max(float(p.max()) for p in search.probs)}


def simulate_seeds(config: MdenasConfig, seeds: range | list[int], supernet: SimulatedSupernet = SimulatedSupernet()
                   ) -> dict:
    """Mean over seeds of :func:`simulate`'s figures."""
    runs = [simulate(config, supernet, s) for s in seeds]
    return {"conv_most_probable": mean(r["conv_most_probable"] for r in runs),
            "max_p": mean(r["max_p"] for r in runs), "seeds": len(runs)}


# the references' reading: equation 7 as written, the latest score and the dominance rule
REFERENCE_READING = dict(update="sampled", rule="softmax", estimator="latest", ranking="dominance",
                         samples_per_epoch=1, grace_epochs=0)


def reference(config: MdenasConfig) -> MdenasConfig:
    return replace(config, **REFERENCE_READING)


@dataclass(frozen=True)
class SimulatedGrowth:
    """A growth choice in miniature: ``layers`` layers of ``params`` parameters each, one old unit and one
    new per layer. The validation D1 of a path is ``floor`` plus, for every layer that reuses its old unit,
    that layer's cost (``cost`` on average: spread evenly from 0 to twice it over the layers), plus
    Gaussian noise; the old units are a fixed share of the parameters, so the reuse term rewards reuse."""

    layers: int = 13
    params: int = 46_000
    floor: float = 0.05
    cost: float = 0.004     # D1 a layer costs by reusing (13 layers: an all-old path 5.2 points above an all-new)
    noise: float = 0.005


def simulate_growth(config, world: SimulatedGrowth = SimulatedGrowth(), seed: int = 0) -> float:
    """The share of the parameters reused by the path one growth (a :class:`GrowthConfig`) keeps in ``world``."""
    from ragstereo.search.growth import initial_state, validation_score

    run = config.at_budget()
    costs = [2 * world.cost * k / max(world.layers - 1, 1) for k in range(world.layers)]
    probs, counts = initial_state([1] * world.layers, run.c0, run.gamma)
    search = run.new_search([2] * world.layers, torch.Generator().manual_seed(seed), probs, counts)
    noise = torch.Generator().manual_seed(20_000 + seed)
    phi = run.phi_ratio * world.layers * world.params

    def score(path):
        reused = [k == 0 for k in path]
        sigma = world.floor + sum(c for c, r in zip(costs, reused) if r)
        sigma = min(max(sigma + world.noise * float(torch.randn(1, generator=noise)), 0.0), 1.0)
        return validation_score(run.score, sigma, sum(reused) * world.params, phi, run.mu, run.reuse_offset,
                                run.target == "cap"), {}

    run_mdenas(search, run, lambda path: None, lambda path, epoch: None, score)
    return sum(k == 0 for k in search.best()) / world.layers
