"""benchmarks/bench_router_seeds.py rebuilds a run's routers from its saved model: seed 0 is the run's own."""

import json
from dataclasses import replace

import pytest
import torch


@pytest.fixture(scope="module")
def bench(benchmark_script):
    return benchmark_script("bench_router_seeds")


def test_seed_zero_rebuilds_the_runs_routers_exactly_and_other_seeds_differ(bench, smoke_rag_run):
    config, model, rows = bench.frame_features(smoke_rag_run, torch.device("cpu"))
    assert [r[0] for r in rows] == ["cloudy", "foggy", "rainy", "sunny"]
    recorded = json.loads((smoke_rag_run / "results.json").read_text())["routing"]["routers"]
    base = model.router("scene-router").config
    for name, change in (("scene-router", {}), ("expert-gate", {"lam": 0.0})):
        again = bench.accuracy(replace(base, **change), rows, config["seed"], 0)
        assert again["accuracy"] == recorded[name]["accuracy"]
        assert again["per_scene"] == recorded[name]["per_scene"]
    # the autoencoders themselves: seed 0 gives the saved scene router's weights, seed 1 others
    from ragstereo.router.router import SceneRouter
    from ragstereo.core.seeds import derive_seed

    def rebuilt(seed):
        router = SceneRouter(rows[0][1].shape[1], base)
        for i, (_, train, held_out, _) in enumerate(rows):
            router.add_scene(train, held_out, bench.router_seed(config["seed"], i, seed))
        return router

    saved = model.router("scene-router").state_dict()
    assert all(torch.equal(v, saved[k]) for k, v in rebuilt(0).state_dict().items())
    assert not all(torch.equal(v, saved[k]) for k, v in rebuilt(1).state_dict().items())
    assert bench.router_seed(config["seed"], 2, 0) == derive_seed(config["seed"], 2, "router")
