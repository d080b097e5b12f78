"""RAG end to end on the smoke preset: zero forgetting bit for bit, resume, the CLI."""

import json
import math
from dataclasses import replace

import pytest
import torch

from ragstereo.cli import main
from ragstereo.continual.runner import run_stream
from ragstereo.continual.strategies import RAG, StrategyContext
from ragstereo.continual.presets import get_preset

SMOKE = get_preset("smoke")


@pytest.fixture(scope="module")
def stream(weather_stream):
    return weather_stream



@pytest.mark.slow
def test_learning_a_new_scene_never_changes_an_old_one(stream, weight_hashes):
    # growth that mixes reused and new units (checked below), so gradients pass through frozen units
    preset = replace(SMOKE, growth=replace(SMOKE.growth, epochs=4, c0=0.0, gamma=1.0, score="error"),
                     search=replace(SMOKE.search, epochs=0))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=3, progress=False))
    rag.learn(stream[0], 0)
    x = torch.rand(2, 3, 48, 96)
    with torch.no_grad():
        before = rag.predict(x, x, 0)
    old = {f"{name}.{i}": weight_hashes(unit) for name, bank in rag.model.banks.items() for i, unit in enumerate(bank)}
    added = {}  # the weights each unit of scene 1 had when it joined the model
    add_unit = rag.model.add_unit

    def record(layer, unit, owner, genotype_index):
        index = add_unit(layer, unit, owner, genotype_index)
        added[layer] = {k: v.detach().clone() for k, v in unit.named_parameters()}
        return index

    rag.model.add_unit = record
    info = rag.learn(stream[1], 1)
    path = rag.model.paths[1]
    owners = [rag.model.owners[n][i] for n, i in zip(rag.model.layers, path)]
    assert 0 in owners and 1 in owners, f"growth should mix old and new units here, got {owners}"
    # growth kept the new unit where it won and deleted it where an old unit won
    for name, k, owner in zip(rag.model.layers, path, owners):
        assert len(rag.model.banks[name]) == (2 if owner == 1 else 1)
        assert k == len(rag.model.banks[name]) - 1 if owner == 1 else k == 0
    assert info["reused_layers"]
    with torch.no_grad():
        after = rag.predict(x, x, 0)
    assert torch.equal(before, after)
    now = {f"{name}.{i}": weight_hashes(unit) for name, bank in rag.model.banks.items() for i, unit in enumerate(bank)}
    for key, hashes in old.items():
        assert now[key] == hashes, f"unit {key} of scene 1 changed"
    # the new units on the path did train: their weights moved from those they joined with
    new_layers = [n for n, owner in zip(rag.model.layers, owners) if owner == 1]
    for name in new_layers:
        unit = rag.model.banks[name][-1]
        moved = [k for k, v in unit.named_parameters() if not torch.equal(v, added[name][k])]
        assert moved or not added[name], f"the new unit of {name} did not train"
    assert any(added[name] for name in new_layers), "no new unit with weights on the path"


@pytest.mark.slow
def test_resume_equals_an_uninterrupted_run(stream, tmp_path):
    short = stream[:3]
    preset = replace(SMOKE, search=replace(SMOKE.search, epochs=1))
    make = lambda: RAG(StrategyContext(preset, torch.device("cpu"), seed=1, progress=False))
    full = run_stream(make(), short, tmp_path / "full", "synthetic-weather", "smoke", seed=1, progress=False)
    assert run_stream(make(), short, tmp_path / "cut", "synthetic-weather", "smoke", seed=1, progress=False,
                      stop_after=1) is None
    assert json.loads((tmp_path / "cut" / "model" / "manifest.json").read_text())["run"]["completed"] == 1
    resumed = run_stream(make(), short, tmp_path / "cut", "synthetic-weather", "smoke", seed=1, progress=False)
    assert resumed.epe == full.epe or all(
        (math.isnan(a) and math.isnan(b)) or a == b for ra, rb in zip(resumed.epe, full.epe) for a, b in zip(ra, rb))
    assert resumed.params == full.params
    with pytest.raises(ValueError, match="another stream"):
        run_stream(make(), stream, tmp_path / "cut", "synthetic-weather", "smoke", seed=1, progress=False)


@pytest.mark.slow
def test_cli_run_smoke_end_to_end(smoke_rag_run):
    out = smoke_rag_run
    printed = (out.parent / "printed.txt").read_text()
    assert "FAE EPE" in printed and "BWT EPE +0.000" in printed
    res = json.loads((out / "results.json").read_text())
    assert set(res) >= {"benchmark", "method", "preset", "scenes", "epe", "d1", "fae", "bwt", "arr", "params",
                        "routing", "seconds"}
    assert res["scenes"] == ["cloudy", "foggy", "rainy", "sunny"]
    assert res["bwt"] == {"epe": 0.0, "d1": 0.0}
    assert math.isnan(res["epe"][0][1]) and not math.isnan(res["epe"][3][0])
    assert len(res["params"]["per_scene"]) == 4 and res["params"]["total"] >= res["params"]["per_scene"][0]
    assert 0.0 <= res["arr"] <= 1.0
    for name in ("config.yaml", "metrics.jsonl", "model/manifest.json", "matrix.png", "last_row.png"):
        assert (out / name).is_file()
    assert "| rag |" in (out / "report.md").read_text() and "report.md" in printed
    log = json.loads((out / "scenes" / "1-foggy.json").read_text())
    assert len(log["search"]["epochs"]) == 2 and "probs" in log["search"]["epochs"][0]
    assert len(log["growth"]["epochs"]) == 3 and len(log["path"]) == 18
    # each scored sample's validation is logged, and the report plots how the probabilities moved
    assert all(len(e["samples"]) == 2 for e in log["search"]["epochs"])
    assert (out / "search.png").stat().st_size > 1000 and "![search](search.png)" in (out / "report.md").read_text()


@pytest.mark.slow
def test_predict_with_a_continual_model_runs_the_chosen_scene_path(tmp_path, capsys, stream):
    preset = replace(SMOKE, search=replace(SMOKE.search, epochs=0))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=0, progress=False))
    run_stream(rag, stream[:2], tmp_path / "run", "synthetic-weather", "smoke", progress=False)
    left, right = stream[1].test[0].left, stream[1].test[0].right
    args = ["predict", "--model", str(tmp_path / "run"), "--left", str(left), "--right", str(right), "--scale", "1",
            "--no-polish"]
    assert main(args + ["--out", str(tmp_path / "d.npy"), "--scene", "cloudy"]) == 0
    assert "path of scene cloudy" in capsys.readouterr().out
    from ragstereo.data import formats
    from ragstereo.data.dataset import load_record

    got, _ = formats.read_npy_disparity(tmp_path / "d.npy")
    sample = load_record(stream[1].test[0])
    with torch.no_grad():
        want = rag.predict(sample["left"][None], sample["right"][None], 0)[0].clamp_min(0).numpy()
    assert abs(got - want).max() < 1e-5
    assert main(args + ["--out", str(tmp_path / "e.npy"), "--scene", "snowy"]) == 2
    assert "not 'snowy'" in capsys.readouterr().err
    # without --scene the router of the checkpoint chooses, as the strategy's own router does
    assert main(args + ["--out", str(tmp_path / "r.npy")]) == 0
    with torch.no_grad():
        chosen = int(rag.routers()["scene-router"](sample["left"][None])[0])
    assert f"routed to scene {stream[chosen].name} (reconstruction errors: cloudy" in capsys.readouterr().out
    routed, _ = formats.read_npy_disparity(tmp_path / "r.npy")
    with torch.no_grad():
        want = rag.predict(sample["left"][None], sample["right"][None])[0].clamp_min(0).numpy()
    assert abs(routed - want).max() < 1e-5


def test_router_is_saved_with_the_model_and_results_hold_routing(tmp_path, stream):
    from ragstereo.inference.model import load_model

    preset = replace(SMOKE, search=replace(SMOKE.search, epochs=0))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=0, progress=False))
    res = run_stream(rag, stream[:2], tmp_path / "run", "synthetic-weather", "smoke", progress=False)
    routing = res.routing
    assert set(routing.routers) == {"scene-router", "expert-gate"}
    for r in routing.routers.values():
        assert len(r.confusion) == 2 and sum(map(sum, r.confusion)) == sum(len(s.test) for s in stream[:2])
        assert r.accuracy == sum(r.confusion[j][j] for j in range(2)) / sum(map(sum, r.confusion))
        assert len(r.epe) == 2 and math.isnan(r.epe[0][1])
    assert routing.confusion == routing.routers["scene-router"].confusion
    assert routing.routers["scene-router"].epe[0] == res.epe[0]  # one scene: routing is exact
    from ragstereo.analysis.report import write_report

    text = write_report(tmp_path / "run").read_text()
    assert "| scene-router |" in text and "| expert-gate |" in text and "| oracle (true scene) |" in text
    model, _ = load_model(tmp_path / "run" / "model")
    x = torch.rand(3, 3, 48, 96)
    for name, route in rag.routers().items():
        loaded = model.route(x, name)
        assert torch.equal(loaded.scene, route(x)) and loaded.errors.shape == (3, 2)
    assert model.default_router == "scene-router"
    model.use_router("expert-gate")  # the default changes; the saved order does not
    assert list(model.routers) == ["scene-router", "expert-gate"]
    assert torch.equal(model.route(x).scene, rag.routers()["expert-gate"](x))


@pytest.mark.slow
@pytest.mark.parametrize("part", ["feature", "matching"])
def test_growth_of_one_part_reuses_the_other_parts_first_units_frozen(stream, part):
    # growth that favours new units (c0 0, gamma 0.05, the error score): the other part never gets any
    preset = replace(SMOKE, growth=replace(SMOKE.growth, epochs=4, c0=0.0, gamma=0.05, score="error", parts=(part,)),
                     search=replace(SMOKE.search, epochs=0))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=3, progress=False))
    rag.learn(stream[0], 0)
    for i in (1, 2):
        rag.learn(stream[i], i)
    for name, k in zip(rag.model.layers, rag.model.paths[2]):
        if not name.startswith(part):
            assert len(rag.model.banks[name]) == 1 and k == 0 and rag.model.owners[name] == [0]
    grown = [n for n in rag.model.layers if n.startswith(part) and len(rag.model.banks[n]) > 1]
    assert grown, "the growing part should add new units at these settings"
    assert all(rag.model.owners[n][-1] > 0 for n in grown)


def test_with_new_head_every_scene_has_its_own_head_and_old_paths_stay(stream, weight_hashes):
    # growth that favours old units (c0 10, gamma 20): without new_head the head would be reused too
    preset = replace(SMOKE, growth=replace(SMOKE.growth, epochs=2, c0=10.0, gamma=20.0, new_head=True),
                     search=replace(SMOKE.search, epochs=0))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=3, progress=False))
    rag.learn(stream[0], 0)
    first = weight_hashes(rag.model.scene_units(0))
    rag.learn(stream[1], 1)
    head = rag.model.layers.index("matching_head")
    assert [path[head] for path in rag.model.paths] == [0, 1] and rag.model.owners["matching_head"] == [0, 1]
    assert weight_hashes(rag.model.scene_units(0)) == first  # the first scene's path is untouched


@pytest.mark.parametrize("winner", ["grown", "new"])
def test_the_reuse_guard_keeps_the_grown_path_or_gives_the_scene_new_units(stream, weight_hashes, monkeypatch, winner):
    # growth that favours old units (c0 10, gamma 20), so the guard has reused layers to weigh
    import ragstereo.continual.strategies.rag as rag_module

    preset = replace(SMOKE, growth=replace(SMOKE.growth, epochs=2, c0=10.0, gamma=20.0, guard_steps=2),
                     search=replace(SMOKE.search, epochs=0))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=3, progress=False))
    rag.learn(stream[0], 0)
    first = weight_hashes(rag.model.scene_units(0))
    real_choose, seen = rag_module.choose, {}

    def rigged(candidates, *args, frozen=None, **kwargs):
        kept, log = real_choose(candidates, *args, frozen=frozen, **kwargs)  # the trials run for real
        seen.update(frozen=frozen, names=list(candidates), log=log)
        return winner, {**log, "kept": winner}

    monkeypatch.setattr(rag_module, "choose", rigged)
    info = rag.learn(stream[1], 1)
    assert seen["names"] == ["grown", "new"] and seen["frozen"]["grown"]  # reused layers train frozen in the trial
    assert set(seen["log"]["val"]) == {"grown", "new"} and info["growth"]["guard"]["kept"] == winner
    owners = [rag.model.owners[n][k] for n, k in zip(rag.model.layers, rag.model.paths[1])]
    if winner == "new":  # a network of the scene's own: nothing reused, one new unit per layer
        assert owners == [1] * len(owners) and not info["reused_layers"]
        assert all(len(bank) == 2 for bank in rag.model.banks.values())
    else:
        assert info["reused_layers"] == seen["frozen"]["grown"] and 0 in owners
    assert weight_hashes(rag.model.scene_units(0)) == first  # the first scene's path is untouched either way
