import math

import pytest
import torch

from ragstereo.nn.genotype import BASE_GENOTYPE
from ragstereo.nn.growing import GrowingNet
from ragstereo.nn.network import NetConfig, count_parameters
from ragstereo.search.cells import CHOICES, derive_genotype
from ragstereo.search.growth import GrowthConfig, initial_state, validation_score
from ragstereo.search.mdenas import MultinomialSearch

TINY = NetConfig(maxdisp=24, feature_width=2, matching_width=2)


def test_initial_state_matches_the_paper():
    probs, counts = initial_state([1, 3], c0=10, gamma=2)
    # t - 1 = 3 old units: old = gamma / (gamma (t - 1) + 1) = 2 / 7, new = 1 / 7
    assert probs[1] == pytest.approx([2 / 7, 2 / 7, 2 / 7, 1 / 7])
    assert probs[0] == pytest.approx([2 / 3, 1 / 3])
    assert counts[1] == [10, 10, 10, 0]


def test_validation_scores():
    assert validation_score("error", 0.2, 0, 100) == pytest.approx(0.8)
    assert validation_score("reuse", 0.19, 50, 100) == pytest.approx(0.9 * math.log(1.5))
    assert validation_score("linear", 0.19, 50, 100, mu=0.9) == pytest.approx(0.9 * 0.9 + 0.1 * math.log(1.5))
    # an all-new path reuses nothing and scores 0 under the reuse score
    assert validation_score("reuse", 0.0, 0, 100) == 0.0
    with pytest.raises(ValueError):
        validation_score("other", 0.1, 1, 1)


def _search_with_node2(best):
    search = MultinomialSearch([2] * len(CHOICES), torch.Generator())
    for k, (part, (node, state)) in enumerate(CHOICES):
        if part == "feature" and node == 2:
            search.probs[k] = torch.tensor(best[state], dtype=torch.float64)
    return search


# feature node 2: per input state, (p conv, p skip); state 3 is the most confident edge, but for skip
NODE2 = {3: [0.1, 0.9], 0: [0.8, 0.2], 1: [0.6, 0.4], 2: [0.55, 0.45]}


def test_derive_genotype_ranks_edges_by_their_non_skip_op_as_the_references():
    genotype = derive_genotype(_search_with_node2(NODE2))
    assert genotype.feature[2] == ((0, "conv"), (1, "conv"))
    # every other node is at 0.5 / 0.5: the lowest states win the tie, conv wins the op tie
    assert genotype.feature[0] == ((0, "conv"), (1, "conv"))


def test_derive_genotype_by_the_best_op_including_skip():
    genotype = derive_genotype(_search_with_node2(NODE2), edge_ranking="max")
    assert genotype.feature[2] == ((0, "conv"), (3, "skip"))


def test_derive_genotype_caps_skip_edges_per_cell():
    skip_everywhere = MultinomialSearch([2] * len(CHOICES), torch.Generator(),
                                        probs=[[0.3 - 0.01 * k, 0.7 + 0.01 * k] for k in range(len(CHOICES))])
    free = derive_genotype(skip_everywhere)
    capped = derive_genotype(skip_everywhere, max_skip=2)
    count = lambda g, part: sum(op == "skip" for node in g.part(part) for _, op in node)
    assert count(free, "feature") == 6 and count(free, "matching") == 6
    assert count(capped, "feature") == 2 and count(capped, "matching") == 2
    # node 2 takes its states 0 and 1 (highest p conv); their skips are the most confident of the
    # chosen edges, so they are the two kept
    kept = [(j, s) for j, node in enumerate(capped.feature) for s, op in node if op == "skip"]
    assert kept == [(2, 0), (2, 1)]


def test_run_max_skip_option_reaches_the_cell_search_only():
    from ragstereo.cli import build_parser, resolve_preset

    preset = resolve_preset(build_parser().parse_args(["run", "--preset", "smoke", "--max-skip", "0"]))
    assert preset.search.max_skip == 0
    default = resolve_preset(build_parser().parse_args(["run", "--preset", "smoke"]))
    assert default.search.max_skip == 2 and preset.growth == default.growth and preset.train == default.train
    assert resolve_preset(build_parser().parse_args(["run", "--no-skip-cap"])).search.max_skip is None
    with pytest.raises(ValueError, match="contradict"):
        resolve_preset(build_parser().parse_args(["run", "--no-skip-cap", "--max-skip", "1"]))
    assert resolve_preset(build_parser().parse_args(["run", "--preset", "smoke"])).search.inherit_base
    assert not resolve_preset(build_parser().parse_args(["run", "--preset", "smoke",
                                                         "--no-inherit-base"])).search.inherit_base


def test_growing_net_paths_owners_and_accounting():
    net = GrowingNet(TINY)
    with pytest.raises(RuntimeError, match="begin_scene"):
        net.add_new_unit(net.layers[0], torch.nn.Identity())
    net.begin_scene(BASE_GENOTYPE)
    first = [net.add_new_unit(n, u) for n, u in net.new_units(BASE_GENOTYPE).items()]
    net.commit_path(first)
    with pytest.raises(RuntimeError, match="paths stored"):
        net.commit_path(first)  # one path per begun scene
    net.begin_scene(BASE_GENOTYPE)
    assert not any(p.requires_grad for p in net.parameters())  # the first scene's units are frozen
    for name, unit in net.new_units(BASE_GENOTYPE).items():
        net.add_new_unit(name, unit)
    second = [1 if i % 2 else 0 for i in range(len(net.layers))]
    for name, k in zip(net.layers, second):
        if k == 0:
            net.remove_unit(name, 1)  # the new unit lost: delete it
    with pytest.raises(ValueError, match="names no unit"):
        net.commit_path([1] * len(net.layers))
    net.commit_path(second)
    assert net.owned_units(second, 1) == [net.banks[n][1] for n, k in zip(net.layers, second) if k == 1]
    assert net.owners[net.layers[1]] == [0, 1] and net.genotypes[net.layers[1]] == [0, 1]
    total, reused = net.path_parameters(second, 1)
    assert total == net.path_parameters(first, 0)[0]
    assert reused == sum(count_parameters(net.banks[n][0]) for n, k in zip(net.layers, second) if k == 0)
    assert all(len(net.banks[n]) == 1 + k for n, k in zip(net.layers, second))
    with pytest.raises(ValueError, match="stored path"):
        net.remove_unit(net.layers[0], 0)
    rebuilt = GrowingNet.from_structure(net.structure())
    rebuilt.load_state_dict(net.state_dict())
    x = torch.rand(1, 3, 24, 48)
    net.eval(), rebuilt.eval()
    with torch.no_grad():
        assert torch.equal(net.forward_scene(1, x, x), rebuilt.forward_scene(1, x, x))


def test_new_units_inherit_the_supernet_weights_of_their_ops():
    from ragstereo.nn.cell import inherit_weights
    from ragstereo.nn.genotype import Genotype
    from ragstereo.nn.network import StereoNet

    torch.manual_seed(0)
    supernet = StereoNet(TINY, supernet=True)
    mixed = Genotype(feature=(((0, "conv"), (1, "skip")), ((1, "conv"), (2, "conv")), ((0, "skip"), (3, "conv"))),
                     matching=(((0, "conv"), (1, "conv")), ((0, "conv"), (2, "skip")), ((2, "conv"), (3, "conv"))))
    net = StereoNet(TINY, mixed)
    for name, unit in net.units.items():
        inherit_weights(unit, supernet.units[name])
    have = supernet.state_dict()
    for key, value in net.state_dict().items():
        parts = key.split(".")
        if parts[2] == "edges":  # units.<layer>.edges.<node>_<state>.<rest>: the supernet keys the op too
            node, state = (int(x) for x in parts[3].split("_"))
            op = dict(mixed.part(parts[1].split("_")[0])[node])[state]
            key = ".".join(parts[:4] + [op] + parts[4:])
        assert torch.equal(value, have[key]), key
    with pytest.raises(ValueError):
        inherit_weights(net.units["feature_cell0"], supernet.units["matching_cell0"])


def test_a_network_passes_its_ops_to_the_supernet_and_back_and_leaves_the_other_ops():
    from ragstereo.nn.cell import inherit_into_supernet, inherit_weights
    from ragstereo.nn.genotype import Genotype
    from ragstereo.nn.network import StereoNet

    torch.manual_seed(0)
    mixed = Genotype(feature=(((0, "conv"), (1, "skip")), ((1, "conv"), (2, "conv")), ((0, "skip"), (3, "conv"))),
                     matching=(((0, "conv"), (1, "conv")), ((0, "conv"), (2, "skip")), ((2, "conv"), (3, "conv"))))
    net, supernet = StereoNet(TINY, mixed), StereoNet(TINY, supernet=True)
    before = {k: v.clone() for k, v in supernet.state_dict().items()}
    for name, unit in supernet.units.items():
        inherit_into_supernet(unit, net.units[name])
    back = StereoNet(TINY, mixed)
    for name, unit in back.units.items():
        inherit_weights(unit, supernet.units[name])
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in back.state_dict().items())
    after = supernet.state_dict()
    # feature node 0 has a skip on state 1: that edge's conv keeps the supernet's own weights
    assert torch.equal(after["units.feature_cell0.edges.0_1.conv.0.weight"],
                       before["units.feature_cell0.edges.0_1.conv.0.weight"])
    assert torch.equal(after["units.feature_cell0.edges.0_0.conv.0.weight"],
                       net.state_dict()["units.feature_cell0.edges.0_0.0.weight"])
    changed = {k for k in after if not torch.equal(after[k], before[k])}
    assert changed and len(changed) <= len(net.state_dict())
    with pytest.raises(ValueError):
        inherit_into_supernet(supernet.units["matching_cell0"], net.units["feature_cell0"])


def test_recalibrate_batchnorm_rebuilds_only_the_given_units_and_restores_modes():
    from ragstereo.nn.network import StereoNet
    from ragstereo.train.trainer import recalibrate_batchnorm

    torch.manual_seed(0)
    net = StereoNet(TINY)
    net.eval()
    target, other = net.units["feature_stem0"].conv[1], net.units["feature_stem1"].conv[1]
    other_before = other.running_mean.clone()
    x = torch.rand(2, 3, 24, 48)
    batches = iter([{"left": x, "right": x}] * 3)
    recalibrate_batchnorm([net.units["feature_stem0"]], net, batches, 3, torch.device("cpu"))
    # three identical batches, momentum None: the running mean is that batch's channel mean of the conv output
    conv_out = net.units["feature_stem0"].conv[0](torch.cat([x, x]))
    assert torch.allclose(target.running_mean, conv_out.mean((0, 2, 3)), atol=1e-6)
    assert torch.equal(other.running_mean, other_before)
    assert not target.training and target.momentum == 0.1


def test_new_units_take_what_they_share_with_the_base_network_from_it():
    from ragstereo.nn.cell import inherit_shared
    from ragstereo.nn.genotype import BASE_GENOTYPE, Genotype
    from ragstereo.nn.network import StereoNet

    torch.manual_seed(0)
    base = StereoNet(TINY, BASE_GENOTYPE)
    # node 1 reads state 0 (not in the base chain) and state 2 (in it); node 2 has a skip on a base edge
    mixed = Genotype(feature=(((0, "conv"), (1, "conv")), ((0, "conv"), (2, "conv")), ((2, "skip"), (3, "conv"))),
                     matching=BASE_GENOTYPE.matching)
    net = StereoNet(TINY, mixed)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    shared = inherit_shared(net.units["feature_cell0"], base.units["feature_cell0"])
    assert "pre0.0.weight" in shared and "edges.1_2.0.weight" in shared and "edges.0_0.0.weight" in shared
    assert not any(k.startswith("edges.1_0.") for k in shared)  # a conv the base genotype does not have there
    cell, source = net.units["feature_cell0"].state_dict(), base.units["feature_cell0"].state_dict()
    assert all(torch.equal(cell[k], source[k]) for k in shared)
    assert torch.equal(cell["edges.1_0.0.weight"], before["units.feature_cell0.edges.1_0.0.weight"])
    assert len(inherit_shared(net.units["feature_stem0"], base.units["feature_stem0"])) == len(
        base.units["feature_stem0"].state_dict())  # a stem is copied whole
    assert inherit_shared(net.units["matching_cell0"], base.units["matching_cell0"]) == list(
        base.units["matching_cell0"].state_dict())


def test_a_search_sample_is_a_genotype_and_updates_only_what_ran():
    from ragstereo.search.cells import INPUTS, active_choices, input_pairs, num_candidates, sample_genotype

    search = MultinomialSearch(num_candidates(), torch.Generator().manual_seed(0))
    assert num_candidates()[len(CHOICES):] == [1, 3, 6] * 2  # input pairs of nodes 0, 1, 2 per part
    for _ in range(5):
        sampled = search.sample()
        genotype = sample_genotype(sampled)
        for (part, j), k in zip(INPUTS, sampled[len(CHOICES):]):
            assert tuple(s for s, _ in genotype.part(part)[j]) == input_pairs(j)[k]
        active = active_choices(sampled)
        assert sum(active[:len(CHOICES)]) == 12 and all(active[len(CHOICES):])
        before = [p.clone() for p in search.probs]
        search.update(sampled, 1.0, active)
        # an edge the sample did not keep records nothing and keeps its probabilities
        for k, on in enumerate(active):
            if not on:
                assert search.visits[k].sum() == 0 or torch.equal(search.probs[k], before[k])


def test_derive_genotype_takes_each_nodes_most_probable_input_pair():
    from ragstereo.search.cells import num_candidates

    search = MultinomialSearch(num_candidates(), torch.Generator())
    feature_node2 = len(CHOICES) + 2  # INPUTS: feature nodes 0, 1, 2, then matching
    search.probs[feature_node2] = torch.tensor([0.05, 0.05, 0.05, 0.05, 0.05, 0.75], dtype=torch.float64)
    assert derive_genotype(search).feature[2] == ((2, "conv"), (3, "conv"))  # pair 5 of (0..3 choose 2)


def _reuse(seeds=range(8), **settings):
    from dataclasses import replace

    from ragstereo.continual.presets import get_preset
    from ragstereo.search.simulation import simulate_growth

    growth = replace(get_preset("cpu").growth, **settings)
    return [simulate_growth(growth, seed=s) for s in seeds]


def test_c0_10_and_20_give_identical_growth_at_the_papers_gamma_read_literally_and_differ_read_relative():
    # gamma 2, 28 updates: no new unit's record reaches an old unit's 10, so c0 cannot change a dominance
    # comparison
    assert _reuse(c0=10.0, gamma=2.0) == _reuse(c0=20.0, gamma=2.0)
    relative = _reuse(budget="relative", c0=10.0, gamma=2.0), _reuse(budget="relative", c0=20.0, gamma=2.0)
    assert relative[0] != relative[1] and sum(relative[1]) <= sum(relative[0])  # more record, less reuse


def test_c0_changes_the_growth_at_the_default_gamma():
    # gamma 1: new units start level with old ones, so the old units' record decides comparisons
    low, mid, high = _reuse(c0=0.0), _reuse(c0=10.0), _reuse(c0=20.0)
    assert mid != high and sum(low) > sum(mid) >= sum(high)  # more record, less reuse


def test_the_relative_budget_scales_c0_by_the_updates_and_leaves_alpha():
    growth = GrowthConfig(epochs=8, steps_per_epoch=8, samples_per_epoch=4, grace_epochs=1, budget="relative")
    run = growth.at_budget()
    assert growth.updates == 28 and run.c0 == pytest.approx(10 * 28 / 360) and run.alpha == growth.alpha
    assert run.budget == "literal" and GrowthConfig().at_budget() == GrowthConfig()


def test_the_paper_budget_is_the_paper_presets_growth():
    from ragstereo.continual.presets import get_preset
    from ragstereo.search.growth import PAPER_UPDATES

    assert get_preset("paper").growth.updates == PAPER_UPDATES
    assert get_preset("paper").growth.at_budget().c0 == get_preset("paper").growth.c0  # relative is literal there


def test_a_capped_target_lets_phi_change_the_growth_and_an_open_one_barely():
    low, high = _reuse(target="cap", phi_ratio=1 / 3, gamma=2.0), _reuse(target="cap", phi_ratio=1.0, gamma=2.0)
    assert sum(low) < sum(high) - 1.0  # a larger target, more reuse (the paper's direction), by layers
    low, high = _reuse(target="cap", phi_ratio=1 / 3), _reuse(target="cap", phi_ratio=1.0)
    assert sum(low) < sum(high)  # the same direction at the default gamma 1, which reuses less to begin with
    # capped: reuse past the target scores as the target, so accuracy alone ranks such paths
    assert validation_score("reuse", 0.1, 90, 50, cap=True) == validation_score("reuse", 0.1, 50, 50, cap=True)
    assert validation_score("reuse", 0.0, 90, 50, cap=True) > validation_score("reuse", 0.1, 90, 50, cap=True)


def test_the_reference_floor_ranks_all_new_paths_by_their_error():
    assert validation_score("reuse", 0.05, 0, 100) == validation_score("reuse", 0.40, 0, 100) == 0.0  # eq. 9
    better, worse = (validation_score("reuse", s, 0, 100, offset=1.5) for s in (0.05, 0.40))
    assert better > worse > 0 and better == pytest.approx(math.sqrt(0.95) * math.log(1.5))


@pytest.mark.parametrize("bad", [dict(budget="paper"), dict(target="soft"), dict(reuse_offset=0.5)])
def test_growth_readings_it_does_not_know_are_refused(bad):
    with pytest.raises(ValueError):
        GrowthConfig(**bad)


def test_a_run_recorded_before_a_setting_existed_resumes_where_the_setting_is_at_its_default():
    from ragstereo.continual.runner import differences

    saved = {"settings": {"growth": {"c0": 10.0}}}
    assert differences(saved, {"settings": {"growth": {"c0": 10.0, "budget": "literal", "target": "open"}}}) == []
    assert differences(saved, {"settings": {"growth": {"c0": 10.0, "budget": "relative"}}}) == ["settings.growth.budget"]
