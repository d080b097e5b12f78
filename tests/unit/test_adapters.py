"""Adaptive reuse: an earlier scene's unit with BatchNorm of the new scene's own."""

import pytest
import torch

from ragstereo.nn.genotype import BASE_GENOTYPE
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.network import NetConfig, count_parameters

TINY = NetConfig(maxdisp=24, feature_width=2, matching_width=2)


def _two_scenes(seed=0):
    """A net whose first scene holds trained-looking units, and a second scene begun with an adapter
    on every layer (path: the adapters)."""
    torch.manual_seed(seed)
    net = GrowingNet(TINY)
    net.begin_scene(BASE_GENOTYPE)
    net.commit_path([net.add_new_unit(n, u) for n, u in net.new_units(BASE_GENOTYPE).items()])
    x = torch.rand(2, 3, 24, 48)
    net.train()
    with torch.no_grad():  # statistics of their own, away from BatchNorm's defaults
        net.forward_scene(0, x, x.roll(2, dims=3))
    net.begin_scene(BASE_GENOTYPE)
    adapters = [net.add_adapter(name, 0) for name in net.layers]
    return net, adapters


def _train_adapters(net, path, steps=3):
    own = net.owned_units(path, 1)
    params = [p for unit in own for p in unit.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=0.05)
    for _ in range(steps):
        net.train_only(own)
        left = torch.rand(2, 3, 24, 48)
        loss = net.forward_path(path, left, left.roll(3, dims=3)).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return params


def test_training_an_adapter_leaves_the_earlier_path_bit_identical_and_trains_batchnorm_only():
    net, adapters = _two_scenes()
    x, y = torch.rand(1, 3, 24, 48), torch.rand(1, 3, 24, 48)
    net.eval()
    before = net.forward_scene(0, x, y).detach().clone()
    frozen = {k: v.clone() for k, v in net.state_dict().items() if ".0." in k}  # every layer's unit 0
    params = _train_adapters(net, adapters)
    assert params and all(p.requires_grad for p in params)
    net.eval()
    assert torch.equal(net.forward_scene(0, x, y), before)
    now = net.state_dict()
    assert all(torch.equal(now[k], v) for k, v in frozen.items())
    for name in net.layers:
        base, adapter = net.banks[name][0], net.banks[name][1]
        for (key, a), b in zip(adapter.state_dict().items(), base.state_dict().values()):
            is_norm = any(part in key for part in ("running_", "num_batches")) or \
                isinstance(dict(adapter.named_modules()).get(key.rsplit(".", 1)[0]),
                           torch.nn.modules.batchnorm._BatchNorm)
            assert torch.equal(a, b) != is_norm or "num_batches" in key, (name, key)  # convs copied, norms moved


def test_an_adapter_counts_its_copy_as_reused_and_its_batchnorm_as_the_scenes():
    net, adapters = _two_scenes()
    total, reused = net.path_parameters(adapters, 1)
    own = sum(net.own_parameters(name, 1) for name in net.layers)
    assert total == net.path_parameters([0] * len(net.layers), 0)[0] and reused == total - own
    assert 0 < own < total / 10
    assert net.unique_parameters() == total + own < count_parameters(net)  # the copies count once
    assert all(net.reuses(name, 1, 1) for name in net.layers)


def test_an_adapter_is_saved_and_loaded_with_its_base_and_refused_on_a_unit_of_its_own_scene():
    net, adapters = _two_scenes()
    _train_adapters(net, adapters)
    net.commit_path(adapters)
    rebuilt = GrowingNet.from_structure(net.structure())
    rebuilt.load_state_dict(net.state_dict())
    assert rebuilt.adapts == net.adapts and rebuilt.unique_parameters() == net.unique_parameters()
    x, y = torch.rand(1, 3, 24, 48), torch.rand(1, 3, 24, 48)
    net.eval(), rebuilt.eval()
    with torch.no_grad():
        assert torch.equal(net.forward_scene(1, x, y), rebuilt.forward_scene(1, x, y))
    net.begin_scene(BASE_GENOTYPE)
    with pytest.raises(ValueError, match="earlier scene"):
        net.add_adapter(net.layers[0], 2)  # no such unit
    index = net.add_adapter(net.layers[0], 1)  # an adapter of the second scene's adapter, for the third
    assert net.adapts[net.layers[0]] == [-1, 0, 1]
    net.remove_unit(net.layers[0], index)  # not on a path: it goes
    assert net.adapts[net.layers[0]] == [-1, 0]


@pytest.mark.slow
def test_growth_with_adapters_keeps_one_candidate_of_the_scene_per_layer(weather_stream):
    from dataclasses import replace

    from ragstereo.continual.presets import get_preset
    from ragstereo.search.growth import grow

    preset = get_preset("smoke")
    scene = weather_stream[1]
    net = GrowingNet(preset.net)
    net.begin_scene(BASE_GENOTYPE)
    net.commit_path([net.add_new_unit(n, u) for n, u in net.new_units(BASE_GENOTYPE).items()])
    net.begin_scene(BASE_GENOTYPE)
    config = replace(preset.growth, adapters=True)
    path, log = grow(net, BASE_GENOTYPE, 1, scene.train, scene.val, preset.train, config, 10_000,
                     torch.device("cpu"), seed=0, progress=False)
    net.commit_path(path)
    assert all(len(net.banks[name]) <= 2 for name in net.layers)  # the old unit and at most one of the scene
    assert log["adapted"] == [True] * len(net.layers) and len(log["epochs"][0]["probs"][0]) == 3
    kinds = {name: ("old" if net.owners[name][k] == 0 else "adapter" if net.adapts[name][k] >= 0 else "new")
             for name, k in zip(net.layers, path)}
    assert set(log["adapters"]) == {n for n, kind in kinds.items() if kind == "adapter"}
    assert set(log["reused_layers"]) == {n for n, kind in kinds.items() if kind != "new"}


@pytest.mark.slow
def test_a_path_with_adapters_exports_and_answers_as_pytorch(tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from ragstereo.inference.export import check_export, export_model
    from ragstereo.inference.model import ScenePaths

    net, adapters = _two_scenes()
    _train_adapters(net, adapters)
    net.commit_path(adapters)
    model = ScenePaths(net.eval(), ["first", "second"])
    export_model(model, tmp_path, ["second"], size=(48, 96))
    worst = check_export(model, tmp_path, [(48, 96)])
    assert worst["second"] < 1e-3, worst
