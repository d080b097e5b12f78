"""Every registered strategy: two smoke scenes, learn, predict, save and load round trip."""

import math
from dataclasses import replace

import pytest
import torch

from ragstereo.continual.runner import run_stream
from ragstereo.continual.strategies import STRATEGIES, StrategyContext
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.inference.model import load_model
from ragstereo.continual.presets import get_preset

SMOKE = get_preset("smoke")
PRESET = replace(SMOKE, search=replace(SMOKE.search, epochs=1), train=replace(SMOKE.train, steps=2))


@pytest.fixture(scope="module")
def stream():
    return load_benchmark("synthetic-weather", preset="smoke", progress=False)[:2]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_strategy_contract(name, stream, tmp_path):
    make = lambda: STRATEGIES[name](StrategyContext(PRESET, torch.device("cpu"), seed=0, progress=False))
    strategy = make()
    res = run_stream(strategy, stream, tmp_path / "run", "synthetic-weather", "smoke", progress=False)
    assert res.method == name and res.scenes == [s.name for s in stream]
    assert all(not math.isnan(v) for v in res.epe[1]) and math.isnan(res.epe[0][1])
    if strategy.sees_all_scenes:
        assert res.bwt is None and math.isnan(res.epe[0][0])
    else:
        assert not math.isnan(res.epe[0][0]) and res.bwt is not None
    counts = strategy.parameter_counts()
    assert len(counts["per_scene"]) == 2 and counts["total"] >= max(counts["per_scene"])

    left, right = torch.rand(2, 3, 48, 96), torch.rand(2, 3, 48, 96)
    with torch.no_grad():
        pred = strategy.predict(left, right)
        known = strategy.predict(left, right, 1)
    assert pred.shape == known.shape == (2, 48, 96) and torch.isfinite(pred).all()

    description, tensors = strategy.state()
    again = make()
    again.begin(stream)
    again.load_state(description, tensors)
    with torch.no_grad():
        assert torch.equal(again.predict(left, right), pred)
        assert torch.equal(again.predict(left, right, 1), known)
    assert again.parameter_counts() == counts

    model, _ = load_model(tmp_path / "run" / "model")  # what predict and stream run
    with torch.no_grad():
        assert torch.allclose(model(left, right), pred, atol=1e-6)
