import random

import pytest
import torch

from ragstereo.nn.cell import Cell, resample
from ragstereo.nn.genotype import BASE_GENOTYPE, Genotype, all_edges, random_genotype
from ragstereo.nn.network import (LAYOUTS, NetConfig, StereoNet, cost_volume, count_parameters, from_layout,
                                  linear_resize_matrix, soft_argmin, to_layout)
from ragstereo.nn.ops import Conv3d, ConvBNReLU

TINY = NetConfig(maxdisp=24, feature_width=2, matching_width=2)


def test_genotype_json_round_trip():
    g = Genotype(feature=(((1, "skip"), (0, "conv")), ((2, "conv"), (0, "skip")), ((3, "conv"), (1, "conv"))),
                 matching=BASE_GENOTYPE.matching)
    assert Genotype.from_json(g.to_json()) == g


@pytest.mark.parametrize("bad", [
    {"feature": [[[0, "conv"], [0, "conv"]]] * 3, "matching": BASE_GENOTYPE.to_dict()["matching"]},
    {"feature": [[[0, "conv"], [2, "conv"]]] * 3, "matching": BASE_GENOTYPE.to_dict()["matching"]},
    {"feature": [[[0, "pool"], [1, "conv"]]] * 3, "matching": BASE_GENOTYPE.to_dict()["matching"]},
    {"feature": []},
])
def test_invalid_genotypes_are_refused(bad):
    with pytest.raises(ValueError):
        Genotype.from_dict(bad)


def test_each_op_runs_on_the_edge_it_was_chosen_for():
    # node 0 lists its skip edge (from state 1) before its conv edge (from state 0)
    nodes = (((1, "skip"), (0, "conv")), ((2, "conv"), (1, "conv")), ((3, "conv"), (2, "conv")))
    torch.manual_seed(0)
    cell = Cell("feature", nodes, 3, 3, 4).eval()
    assert isinstance(cell.edges["0_0"], ConvBNReLU)
    assert isinstance(cell.edges["0_1"], torch.nn.Identity)
    s0, s1 = torch.randn(1, 3, 6, 6), torch.randn(1, 3, 6, 6)
    with torch.no_grad():
        p0, p1 = cell.pre0(s0), cell.pre1(s1)
        node0 = cell.edges["0_0"](p0) + p1  # conv on state 0, identity on state 1
        out = cell(s0, s1)
    assert torch.allclose(out[:, :4], node0)
    # listing the pairs the other way round builds the same cell
    swapped = tuple((b, a) for a, b in nodes)
    other = Cell("feature", swapped, 3, 3, 4).eval()
    other.load_state_dict(cell.state_dict())
    with torch.no_grad():
        assert torch.equal(other(s0, s1), out)


@pytest.mark.parametrize("scale, size", [(0.5, (3, 4)), (2.0, (12, 16)), (1.0, (6, 8))])
def test_cell_resamples_previous_output_to_its_level(scale, size):
    cell = Cell("matching", BASE_GENOTYPE.matching, 5, 7, 3, scale)
    out = cell(torch.randn(2, 5, 6, 8, 4), torch.randn(2, 7, 6, 8, 4))
    assert out.shape[:2] == (2, 9)
    assert out.shape[2:4] == size


def test_resampling_by_two_is_averaging_and_linear_upsampling():
    x = torch.randn(2, 3, 6, 8, 4).contiguous(memory_format=torch.channels_last_3d)
    assert torch.allclose(resample(x, (3, 4, 2)), torch.nn.functional.avg_pool3d(x, 2), atol=1e-6)
    row = torch.tensor([[[[0.0, 4.0, 8.0]]]])  # (1, 1, 1, 3) -> width 6: 0.75 / 0.25 mixes, edges clamped
    assert torch.allclose(resample(row, (1, 6))[0, 0, 0], torch.tensor([0.0, 1.0, 3.0, 5.0, 7.0, 8.0]))
    assert resample(x, (12, 16, 8)).is_contiguous(memory_format=torch.channels_last_3d)


@pytest.mark.parametrize("hw", [(37, 61), (24, 48), (13, 29)])
def test_any_input_size_gives_a_full_size_disparity(hw):
    net = StereoNet(TINY).eval()
    left, right = torch.rand(1, 3, *hw), torch.rand(1, 3, *hw)
    with torch.no_grad():
        disp = net(left, right)
        # the same as replicate-padding by hand to the stride and cropping the result
        ph, pw = (-hw[0]) % TINY.stride, (-hw[1]) % TINY.stride
        pad = lambda x: torch.nn.functional.pad(x, (0, pw, 0, ph), mode="replicate")
        padded = net(pad(left), pad(right))
    assert disp.shape == (1, *hw)
    assert padded.shape[1:] == (hw[0] + ph, hw[1] + pw)
    assert torch.allclose(disp, padded[:, : hw[0], : hw[1]], atol=1e-5)


def test_cost_volume_known_entries():
    left = torch.arange(1, 6, dtype=torch.float32).view(1, 1, 1, 5)
    right = 10 * left
    vol = cost_volume(left, right, levels=3, layout="dhw")  # (1, 2, D=3, H=1, W=5)
    assert vol.shape == (1, 2, 3, 1, 5)
    # d = 2 at column w holds left[w] and right[w - 2]; zero where w < d
    assert vol[0, 0, 2, 0].tolist() == [0, 0, 3, 4, 5]
    assert vol[0, 1, 2, 0].tolist() == [0, 0, 10, 20, 30]
    assert vol[0, 1, 0, 0].tolist() == [10, 20, 30, 40, 50]


def test_layouts_round_trip():
    vol = torch.randn(1, 2, 3, 4, 5)
    for layout in LAYOUTS:
        assert torch.equal(from_layout(to_layout(vol, layout), layout), vol)


def test_volume_layouts_give_the_same_network_once_kernels_are_permuted():
    torch.manual_seed(0)
    ref = StereoNet(NetConfig(maxdisp=24, feature_width=2, matching_width=2, volume_layout="dhw")).eval()
    fast = StereoNet(NetConfig(maxdisp=24, feature_width=2, matching_width=2, volume_layout="whd")).eval()
    order = LAYOUTS["whd"]  # axes (D, H, W) = (2, 3, 4) of the volume, in the stored order
    state = {}
    for key, value in ref.state_dict().items():
        if value.dim() == 5:  # a 3D kernel (O, I, kD, kH, kW) -> the same axes order as the volume
            value = value.permute(0, 1, *order)
        state[key] = value
    fast.load_state_dict(state)
    left, right = torch.rand(1, 3, 24, 48), torch.rand(1, 3, 24, 48)
    with torch.no_grad():
        a, b = ref(left, right), fast(left, right)
    assert torch.allclose(a, b, atol=1e-4)


def test_soft_argmin_of_a_sharp_peak():
    score = torch.full((1, 1, 4, 2, 2), -50.0)
    score[:, :, 2] = 50.0  # level 2 of 4 at 1/3 resolution
    disp = soft_argmin(score, maxdisp=12, size=(6, 6))
    # level 2 of 4 sits at disparity (2 + 0.5) * 3 - 0.5 = 7 after align_corners=False upsampling
    assert torch.allclose(disp, torch.full_like(disp, 7.0), atol=0.6)


def test_supernet_sampling_switches_paths_without_allocating():
    torch.manual_seed(0)
    net = StereoNet(TINY, supernet=True).eval()
    ids = {id(p) for p in net.parameters()}
    n = count_parameters(net)
    left = torch.rand(1, 3, 24, 48)
    other = random_genotype(random.Random(3), max_skip=2)
    assert net.path == BASE_GENOTYPE  # a new pool runs its base path
    with torch.no_grad():
        a = net(left, left)
        net.sample(other)
        b = net(left, left)
        net.sample(BASE_GENOTYPE)
        c = net(left, left)
    assert {id(p) for p in net.parameters()} == ids and count_parameters(net) == n
    assert not torch.equal(a, b)
    assert torch.equal(a, c)


def _trained_like(net):
    """Random weights and BatchNorm statistics everywhere, so a wrong copy cannot pass by chance."""
    with torch.no_grad():
        for key, tensor in net.state_dict().items():
            if key.endswith("running_var"):
                tensor.copy_(torch.rand_like(tensor) + 0.5)
            elif tensor.is_floating_point():
                tensor.copy_(torch.randn_like(tensor) * 0.3)
    return net


@pytest.mark.parametrize("seed", [None, 1, 7])
def test_a_sampled_supernet_computes_its_subnet_bit_for_bit(seed):
    torch.manual_seed(0)
    genotype = BASE_GENOTYPE if seed is None else random_genotype(random.Random(seed), max_skip=2)
    pool = _trained_like(StereoNet(TINY, supernet=True)).eval()
    sub = pool.subnet(genotype).eval()
    assert not sub.supernet and sub.genotype == genotype
    left, right = torch.rand(1, 3, 24, 48), torch.rand(1, 3, 24, 48)
    pool.sample(genotype)
    with torch.no_grad():
        assert torch.equal(pool(left, right), sub(left, right))
    # the subnet holds copies: training it leaves the pool alone
    before = {k: v.clone() for k, v in pool.state_dict().items()}
    with torch.no_grad():
        next(sub.parameters()).add_(1.0)
    assert all(torch.equal(before[k], v) for k, v in pool.state_dict().items())


def test_a_pool_runs_only_the_two_chosen_inputs_of_each_node():
    pool = _trained_like(StereoNet(TINY, supernet=True)).eval()
    genotype = random_genotype(random.Random(5), max_skip=2)
    pool.sample(genotype)
    kept = {(j, s, op) for j, node in enumerate(genotype.feature) for s, op in node}
    cell = pool.units["feature_cell0"]
    active = {id(m) for m in cell.active()}
    for j, s in all_edges():
        for op, module in cell.edges[f"{j}_{s}"].items():
            if not isinstance(module, torch.nn.Identity):
                assert (id(module) in active) == ((j, s, op) in kept)
    with pytest.raises(ValueError):
        cell.sample(((0, "conv"), (0, "skip")) + genotype.feature[1:])  # one input twice is no genotype
    with pytest.raises(RuntimeError):
        StereoNet(TINY).subnet(BASE_GENOTYPE)


def test_base_parameter_count_matches_the_paper_scale():
    # the paper quotes 0.61 M for its lite base model; ours, all-conv, at the default widths
    assert 0.55e6 < count_parameters(StereoNet(NetConfig())) < 0.65e6


def test_config_validation():
    with pytest.raises(ValueError, match="multiple of 12"):
        NetConfig(maxdisp=40)
    with pytest.raises(ValueError, match="end at 0"):
        NetConfig(feature_path=(0, 1, 1, 1))
    with pytest.raises(ValueError, match="one level"):
        NetConfig(matching_path=(0, 2, 2, 2, 1, 1, 0, 0))


def test_config_differences_name_the_fields_that_differ():
    config = NetConfig()
    assert config.differences(NetConfig()) == []
    other = NetConfig(maxdisp=config.maxdisp + 12, feature_width=config.feature_width + 1)
    assert config.differences(other) == other.differences(config) == ["feature_width", "maxdisp"]


def _soft_argmin_reference(score, maxdisp, size):
    up = torch.nn.functional.interpolate(score, size=(maxdisp, *size), mode="trilinear", align_corners=False)[:, 0]
    prob = torch.softmax(up, dim=1)
    return (prob * torch.arange(maxdisp, dtype=prob.dtype).view(1, -1, 1, 1)).sum(1)


@pytest.mark.parametrize("shape,maxdisp,size", [((2, 1, 4, 5, 7), 12, (15, 21)), ((1, 1, 3, 4, 4), 9, (12, 12)),
                                                ((1, 1, 2, 3, 5), 6, (7, 11))])
def test_soft_argmin_is_trilinear_upsampling_then_the_expectation(shape, maxdisp, size):
    torch.manual_seed(0)
    score = 3 * torch.randn(shape, dtype=torch.float64)
    exact = _soft_argmin_reference(score, maxdisp, size)
    assert torch.allclose(soft_argmin(score, maxdisp, size).double(), exact, atol=1e-4)
    assert torch.allclose(soft_argmin(score.float(), maxdisp, size).double(), exact, atol=1e-4)


def test_linear_resize_matrix_is_one_axis_of_interpolate():
    x = torch.randn(3, 7, dtype=torch.float64)
    for n_out in (21, 14, 3, 7):
        ref = torch.nn.functional.interpolate(x[None], size=n_out, mode="linear", align_corners=False)[0]
        matrix = linear_resize_matrix(7, n_out, dtype=torch.float64)
        assert torch.allclose(x @ matrix.t(), ref, atol=1e-12)
        assert torch.allclose(matrix.sum(1), torch.ones(n_out, dtype=torch.float64))


def test_soft_argmin_stays_float32_under_bfloat16_autocast():
    score = torch.randn(1, 1, 4, 5, 7)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        disp = soft_argmin(score, 12, (15, 21))
    assert disp.dtype == torch.float32
    assert torch.equal(disp, soft_argmin(score, 12, (15, 21)))


def test_small_batch1_volumes_take_the_same_convolution():
    # batch-1 volumes this small go to oneDNN directly (PyTorch would take its slow native kernel)
    torch.manual_seed(0)
    conv = Conv3d(6, 5, 3, 1, 1, bias=True)
    x = torch.randn(1, 6, 7, 5, 3, requires_grad=True)
    y = conv(x)
    ref = torch.nn.functional.conv3d(x, conv.weight, conv.bias, 1, 1)
    assert torch.allclose(y, ref, atol=1e-5)
    (g,) = torch.autograd.grad(y.sum(), x)
    (g_ref,) = torch.autograd.grad(ref.sum(), x)
    assert torch.allclose(g, g_ref, atol=1e-5)
    strided = Conv3d(6, 5, 3, 2, 1, bias=False)
    assert torch.allclose(strided(x), torch.nn.functional.conv3d(x, strided.weight, None, 2, 1), atol=1e-5)


def test_the_export_cost_volume_equals_the_view_based_one(monkeypatch):
    left, right = torch.randn(2, 3, 4, 9), torch.randn(2, 3, 4, 9)
    fast = cost_volume(left, right, levels=5, layout="whd")
    monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)  # the branch torch.export traces
    assert torch.equal(cost_volume(left, right, levels=5, layout="whd"), fast)


def _with_running_statistics(module: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """``module`` in eval mode with BatchNorm statistics and affines far from the identity."""
    gen = torch.Generator().manual_seed(seed)
    for m in module.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.running_mean.copy_(torch.randn(m.num_features, generator=gen))
            m.running_var.copy_(torch.rand(m.num_features, generator=gen) + 0.5)
            m.weight.data.copy_(torch.randn(m.num_features, generator=gen))
            m.bias.data.copy_(torch.randn(m.num_features, generator=gen))
    return module.eval()


@pytest.mark.parametrize("dims", [2, 3])
def test_inference_folds_batchnorm_into_the_convolution(dims):
    torch.manual_seed(0)
    unit = _with_running_statistics(ConvBNReLU(4, 5, dims))
    x = torch.randn(1, 4, *([6] * dims))
    with torch.no_grad():
        assert unit.folds()
        folded = unit(x)
    assert not unit.folds()  # gradients are on: the modules run as they are
    assert torch.allclose(folded, unit(x), atol=1e-5)
    unit.train()
    with torch.no_grad():
        assert not unit.folds()  # batch statistics cannot be folded


@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_an_inference_pass_of_a_resampling_cell_is_the_training_graphs_function(scale):
    # upsampling, the cell maps its inputs before resampling them: the same function (up to rounding)
    torch.manual_seed(0)
    cell = _with_running_statistics(Cell("matching", BASE_GENOTYPE.matching, 5, 7, 3, scale))
    s0, s1 = torch.randn(1, 5, 6, 8, 4), torch.randn(1, 7, 6, 8, 4)
    with torch.inference_mode():
        fast = cell(s0, s1)
    assert torch.allclose(fast, cell(s0, s1), atol=1e-5)


def test_inference_of_a_network_is_the_training_graphs_function():
    torch.manual_seed(0)
    net = _with_running_statistics(StereoNet(TINY), seed=1)
    left, right = torch.rand(1, 3, 24, 48), torch.rand(1, 3, 24, 48)
    with torch.inference_mode():
        fast = net(left, right)
    assert torch.allclose(fast, net(left, right), atol=1e-4)
