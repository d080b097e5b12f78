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
