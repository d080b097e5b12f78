"""--inherit-related: from the second scene on, new units start from the most related earlier scene's units."""

from dataclasses import replace

import pytest
import torch

from ragstereo.continual.strategies import LearnToGrow, StrategyContext
from ragstereo.nn.genotype import BASE_GENOTYPE
from ragstereo.continual.presets import get_preset
from ragstereo.router.features import scene_features

SMOKE = get_preset("smoke")


@pytest.fixture(scope="module")
def stream(weather_stream):
    return weather_stream



def _strategy(related: bool, steps: int):
    preset = replace(SMOKE, search=replace(SMOKE.search, inherit_related=related),
                     growth=replace(SMOKE.growth, epochs=0), train=replace(SMOKE.train, steps=steps))
    return LearnToGrow(StrategyContext(preset, torch.device("cpu"), seed=0, progress=False))


@pytest.mark.parametrize("related", [True, False])
def test_the_second_scene_starts_from_the_first_scenes_units_only_when_asked(stream, related, weight_hashes):
    ltg = _strategy(related, steps=0)  # no training: a scene's units are its starting weights
    assert ltg.learn(stream[0], 0)["related"] is None
    log = ltg.learn(stream[1], 1)
    same = weight_hashes(ltg.model.scene_units(1)) == weight_hashes(ltg.model.scene_units(0))
    assert same is related
    assert (log["related"] is not None) is related
    if related:
        assert log["related"]["scene"] == stream[0].name and len(log["related"]["errors"]) == 1


def test_the_most_related_scene_is_the_one_whose_autoencoder_knows_the_frames(stream, weight_hashes):
    ltg = _strategy(True, steps=1)
    for index in range(2):
        ltg.learn(stream[index], index)
    assert weight_hashes(ltg.model.scene_units(1)) != weight_hashes(ltg.model.scene_units(0))  # trained apart
    for index in range(2):  # the frames of an earlier scene again: its own autoencoder reconstructs them best
        related = ltg._most_related(scene_features(ltg._paths().features(), stream[index], torch.device("cpu")))
        assert related["scene"] == index
        units, _ = ltg._initial_units(BASE_GENOTYPE, None, related)
        assert weight_hashes(units) == weight_hashes(ltg.model.scene_units(index))


def test_the_option_on_the_command_line():
    from ragstereo.cli import build_parser, resolve_preset

    parse = lambda *argv: resolve_preset(build_parser().parse_args(["run", *argv]))
    assert parse("--inherit-related").search.inherit_related is True
    assert parse("--no-inherit-related").search.inherit_related is False
    assert parse().search.inherit_related is SMOKE.search.inherit_related
    with pytest.raises(SystemExit):
        parse("--inherit-related", "--no-inherit-related")
    assert parse("--inherit-related", "--related-units", "whole").search.related_units == "whole"
    assert parse("--inherit-related").search.related_units == "shared"
    with pytest.raises(ValueError, match="needs --inherit-related"):
        parse("--related-units", "whole")


def test_separate_networks_with_the_related_start_are_expert_gates_experts(stream, weight_hashes):
    """No search, no growth and the related start: each scene's network is the one Expert Gate trains
    (initialised from the most related expert, the same training seed), where Expert Gate does not distil."""
    from types import SimpleNamespace

    from ragstereo.continual.strategies import RAG, ExpertGate
    from ragstereo.nn.network import StereoNet, load_from

    torch.manual_seed(3)
    base = StereoNet(SMOKE.net)  # stands for a pretrained base: both methods start from it
    init = SimpleNamespace(base=base, supernet=None, base_weights=lambda net: load_from(net, base) or net)
    preset = replace(SMOKE, search=replace(SMOKE.search, epochs=0, inherit_related=True),
                     growth=replace(SMOKE.growth, epochs=0), train=replace(SMOKE.train, steps=2),
                     baselines=replace(SMOKE.baselines, relatedness=float("inf")))  # Expert Gate never distils
    context = lambda: StrategyContext(preset, torch.device("cpu"), seed=0, progress=False, init=init)
    rag, gate = RAG(context()), ExpertGate(context())
    for index, scene in enumerate(stream[:3]):
        rag_log, gate_log = rag.learn(scene, index), gate.learn(scene, index)
        if index:
            assert rag_log["related"]["scene"] == gate_log["initialised_from"] and not gate_log["distilled"]
        assert weight_hashes(rag.model.scene_units(index)) == weight_hashes(gate.bank.scene_units(index))


@pytest.mark.parametrize("mode", ["shared", "whole"])
def test_a_unit_of_another_cell_mixes_the_related_units_tensors_only_when_shared(stream, mode):
    import random

    from ragstereo.nn.genotype import random_genotype

    ltg = _strategy(True, steps=1)  # trained: no tensor of the first scene's is still at its initial value
    ltg.context.preset = replace(ltg.context.preset, search=replace(ltg.context.preset.search, related_units=mode))
    ltg.learn(stream[0], 0)  # the base genotype
    other = random_genotype(random.Random(1), max_skip=2)
    assert other.feature != BASE_GENOTYPE.feature and other.matching != BASE_GENOTYPE.matching
    old = ltg.model.scene_units(0)
    units, _ = ltg._initial_units(other, None, {"scene": 0, "errors": [0.0]})
    for name, unit in units.items():
        theirs, mine = old[name].state_dict(), unit.state_dict()
        copied = [k for k, v in mine.items() if k in theirs and torch.equal(v, theirs[k])]
        if "_cell" not in name:  # a stem or the head: the same module, copied whole either way
            assert copied == list(mine), name
        elif mode == "whole":  # one source per unit: none of the other cell's tensors
            assert not [k for k in copied if "running" not in k and "num_batches" not in k], name
        else:
            assert copied, name
