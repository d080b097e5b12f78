"""The base guard (search.guard): a derived genotype replaces the base genotype only on evidence."""

import json
from dataclasses import replace

import pytest
import torch

from ragstereo.continual.strategies import RAG, StrategyContext
from ragstereo.continual.strategies import rag as rag_module
from ragstereo.nn.genotype import BASE_GENOTYPE, Genotype
from ragstereo.nn.growing import GrowingNet
from ragstereo.continual.presets import get_preset
from ragstereo.search import guard

SMOKE = get_preset("smoke")
# the base genotype with one skip edge per part: a derived genotype that is not the base one
DERIVED = Genotype.from_dict({part: [[[0, "conv"], [1, "skip"]], [[1, "conv"], [2, "conv"]], [[2, "conv"], [3, "conv"]]]
                              for part in ("feature", "matching")})


@pytest.fixture(scope="module")
def stream(weather_stream):
    return weather_stream



def _candidates():
    net = GrowingNet(SMOKE.net)
    return {"base": (BASE_GENOTYPE, net.new_units(BASE_GENOTYPE)), "derived": (DERIVED, net.new_units(DERIVED))}


def test_trials_train_copies_and_the_lower_validation_error_is_kept(stream, weight_hashes):
    candidates = _candidates()
    before = {name: weight_hashes(units) for name, (_, units) in candidates.items()}
    kept, log = guard.choose(candidates, SMOKE.net, stream[0].train, stream[0].val, SMOKE.train, 2,
                             torch.device("cpu"), seed=0, progress=False)
    assert {name: weight_hashes(units) for name, (_, units) in candidates.items()} == before  # copies trained
    epe = {name: log["val"][name]["epe"] for name in candidates}
    assert kept == min(epe, key=epe.get) and log["kept"] == kept and log["steps"] == 2
    assert log["val"]["derived"]["parameters"] < log["val"]["base"]["parameters"]  # a skip has no weights


def test_a_tie_keeps_the_first_candidate(stream, monkeypatch):
    monkeypatch.setattr(guard, "trial", lambda *args, **kwargs: {"epe": 1.0, "d1": 0.1, "parameters": 1})
    kept, _ = guard.choose(_candidates(), SMOKE.net, stream[0].train, stream[0].val, SMOKE.train, 1,
                           torch.device("cpu"), seed=0, progress=False)
    assert kept == "base"


def test_the_guard_needs_validation_pairs(stream):
    with pytest.raises(ValueError, match="validation"):
        guard.choose(_candidates(), SMOKE.net, stream[0].train, [], SMOKE.train, 1, torch.device("cpu"), seed=0)


@pytest.mark.parametrize("winner", ["base", "derived"])
def test_rag_builds_the_scene_from_the_kept_genotype_with_its_inherited_weights(stream, monkeypatch, winner,
                                                                               weight_hashes):
    search_cells = rag_module.search_cells

    def derive_skip(*args, **kwargs):  # the real search, then a derived genotype that is not the base one
        _, log, supernet = search_cells(*args, **kwargs)
        return DERIVED, log, supernet

    offered = {}

    def decide(candidates, *args, **kwargs):
        offered.update({name: (g, weight_hashes(units)) for name, (g, units) in candidates.items()})
        return winner, {"kept": winner}

    monkeypatch.setattr(rag_module, "search_cells", derive_skip)
    monkeypatch.setattr(rag_module, "choose", decide)
    preset = replace(SMOKE, search=replace(SMOKE.search, guard_steps=1), train=replace(SMOKE.train, steps=0))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=0, progress=False))
    log = rag.learn(stream[0], 0)
    assert list(offered) == ["base", "derived"] and offered["derived"][0] == DERIVED
    genotype = offered[winner][0]
    assert rag.model.scene_genotypes == [genotype] and Genotype.from_dict(log["genotype"]) == genotype
    assert log["guard"] == {"kept": winner}
    # with no training steps the scene's units are exactly the kept candidate's
    assert weight_hashes(rag.model.scene_units(0)) == offered[winner][1]


def test_no_guard_when_the_search_derives_the_base_genotype(stream, monkeypatch):
    search_cells = rag_module.search_cells
    monkeypatch.setattr(rag_module, "search_cells", lambda *a, **k: (BASE_GENOTYPE, *search_cells(*a, **k)[1:]))
    monkeypatch.setattr(rag_module, "choose", lambda *a, **k: pytest.fail("the guard ran"))
    preset = replace(SMOKE, search=replace(SMOKE.search, guard_steps=1))
    rag = RAG(StrategyContext(preset, torch.device("cpu"), seed=0, progress=False))
    assert rag.learn(stream[0], 0)["guard"] is None


def test_guard_steps_option_and_its_preset_default():
    from ragstereo.cli import build_parser, resolve_preset

    parse = lambda *argv: resolve_preset(build_parser().parse_args(["run", *argv]))
    assert parse("--preset", "cpu").search.guard_steps == 50 and parse("--preset", "smoke").search.guard_steps == 0
    assert parse("--preset", "cpu", "--guard-steps", "0").search.guard_steps == 0
    with pytest.raises(SystemExit):
        parse("--guard-steps", "-1")
    with pytest.raises(ValueError, match="guard_steps"):
        replace(SMOKE.search, guard_steps=-1)


def test_the_report_lists_the_guard_decisions(tmp_path):
    from ragstereo.analysis.search_plots import guard_table

    (tmp_path / "scenes").mkdir()
    decision = {"steps": 50, "kept": "base", "val": {"base": {"epe": 1.25, "d1": 0.1}, "derived": {"epe": 1.5, "d1": 0.2}}}
    (tmp_path / "scenes" / "0-cloudy.json").write_text(json.dumps({"scene": "cloudy", "guard": decision}))
    (tmp_path / "scenes" / "1-foggy.json").write_text(json.dumps({"scene": "foggy", "guard": None}))
    table = guard_table(tmp_path)
    assert table.splitlines()[2] == "| cloudy | 1.500 | 1.250 | base | 50 |" and len(table.splitlines()) == 3
    assert guard_table(tmp_path / "nothing") is None
