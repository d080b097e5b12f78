"""The shipped pretraining is one weight pool: its base network is the pool's base path, tensor for tensor."""

import torch

from ragstereo.continual.presets import get_preset
from ragstereo.core.checkpoint import load_checkpoint
from ragstereo.inference.pretrained import resolve_initialisation, shipped_base_model
from ragstereo.nn.genotype import BASE_GENOTYPE


def test_the_shipped_base_is_the_shipped_pools_base_path():
    init = resolve_initialisation("pretrained", get_preset("cpu").net)
    assert init is not None and init.pool, "the shipped supernet should be a weight pool (its paths genotypes)"
    path = init.supernet.subnet(BASE_GENOTYPE).state_dict()
    _, shipped = load_checkpoint(shipped_base_model())
    assert path.keys() == shipped.keys()
    assert all(torch.equal(path[k], v) for k, v in shipped.items())


def _same(unit, source) -> bool:
    mine, theirs = unit.state_dict(), source.state_dict()
    return mine.keys() == theirs.keys() and all(torch.equal(v, theirs[k]) for k, v in mine.items())


def test_a_new_rag_unit_holds_the_tensors_of_one_source():
    import random

    from ragstereo.continual.strategies import RAG, StrategyContext
    from ragstereo.nn.genotype import random_genotype

    preset = get_preset("cpu")
    init = resolve_initialisation("pretrained", preset.net)
    rag = RAG(StrategyContext(preset, torch.device("cpu"), progress=False, init=init))
    import copy

    searched = copy.deepcopy(init.supernet)  # stands for the pool after a scene's search: moved off the base
    with torch.no_grad():
        for parameter in searched.parameters():
            parameter.add_(0.01)
    base_units, inherited = rag._start_units(BASE_GENOTYPE, searched)
    assert all(_same(unit, init.base.units[name]) for name, unit in base_units.items())  # the base, whole
    assert inherited == {name: len(unit.state_dict()) for name, unit in base_units.items()}
    other = random_genotype(random.Random(4), max_skip=2)
    units, inherited = rag._start_units(other, searched)
    path = searched.subnet(other)
    assert inherited is None and all(_same(unit, path.units[name]) for name, unit in units.items())  # the pool's


def test_a_detector_starts_from_a_shipped_detector_and_predict_from_the_stereo_base(tmp_path, monkeypatch):
    from dataclasses import replace

    from ragstereo.core.checkpoint import save_checkpoint
    from ragstereo.inference import shipped
    from ragstereo.inference.pretrained import shipped_pretrained
    from ragstereo.nn.network import StereoNet

    stereo = get_preset("smoke").net
    detector = replace(stereo, task="detection")

    def ship(name, config):
        net = StereoNet(config)
        manifest = {"model": {"type": "stereonet", "config": config.to_dict(), "genotype": None},
                    "pretrain": {"steps_done": 1}}
        save_checkpoint(tmp_path / name / "base" / "model", net.state_dict(), manifest)
        return net

    monkeypatch.setattr(shipped, "PRETRAINED", tmp_path)
    ship("smoke", stereo)
    assert shipped_pretrained(detector) == tmp_path / "smoke"  # no detector ships: the stereo network's units
    head = ship("smoke-detection", detector)  # sorts before "smoke": predict must not take it
    assert shipped_pretrained(detector) == tmp_path / "smoke-detection"
    assert shipped_pretrained(stereo) == tmp_path / "smoke"
    assert shipped_base_model() == tmp_path / "smoke" / "base" / "model"
    init = resolve_initialisation("pretrained", detector)
    assert init.describe()["folder"] == "pretrained:smoke-detection"
    started = init.base_weights(StereoNet(detector))
    assert all(torch.equal(v, head.state_dict()[k]) for k, v in started.state_dict().items())  # head included
    pool = init.search_start()  # no pool was pretrained: the search starts from one whose base path is the detector
    assert init.supernet is None and pool.supernet
    path = pool.subnet(BASE_GENOTYPE).state_dict()
    assert path.keys() == head.state_dict().keys()
    assert all(torch.equal(path[k], v) for k, v in head.state_dict().items())
