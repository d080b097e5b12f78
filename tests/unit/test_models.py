import pytest
import torch

from ragstereo.inference.model import OnePath, ScenePaths, load_model, save_stereonet
from ragstereo.nn.experts import ExpertBank
from ragstereo.nn.network import NetConfig, StereoNet

CFG = NetConfig(maxdisp=12, feature_width=2, matching_width=2)


def test_a_single_network_is_a_one_path_model(tmp_path):
    torch.manual_seed(0)
    net = StereoNet(CFG).eval()
    save_stereonet(tmp_path / "m", net)
    model, _ = load_model(tmp_path / "m")
    assert isinstance(model, OnePath) and not model.per_scene_paths and not model.routed
    assert model.paths == ["model"] and model.selected == 0 and model.config == CFG
    x = torch.rand(1, 3, 12, 24)
    with torch.no_grad():
        assert torch.equal(model(x, x), net(x, x)) and torch.equal(model(x, x, 0), net(x, x))
    with pytest.raises(ValueError, match="one network for every scene"):
        model.select("cloudy")
    with pytest.raises(ValueError, match="has none"):
        model.use_router("scene-router")
    with pytest.raises(RuntimeError, match="no scene router"):
        model.route(x)


def test_scene_paths_run_the_chosen_scene_and_default_to_the_last():
    torch.manual_seed(0)
    bank = ExpertBank(CFG)
    for _ in range(2):
        bank.add(StereoNet(CFG))
    model = ScenePaths(bank, ["cloudy", "foggy"]).eval()
    x = torch.rand(2, 3, 12, 24)
    with torch.no_grad():
        assert model.per_scene_paths and not model.routed and model.selected == 1
        assert torch.equal(model(x, x), bank.experts[1](x, x))
        model.select("cloudy")
        assert torch.equal(model(x, x), bank.experts[0](x, x))
        assert torch.equal(model(x, x, 1), bank.experts[1](x, x))
        model.select(None)
        assert model.selected == 1
    with pytest.raises(ValueError, match="knows the scenes"):
        model.select("rainy")
