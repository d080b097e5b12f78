import math

import pytest
import torch

from ragstereo.search.loop import MdenasConfig, run_mdenas
from ragstereo.search.mdenas import MultinomialSearch
from ragstereo.search.simulation import SimulatedSupernet, reference, simulate_seeds

# wave 1's reading: equation 7 as written (softmax of p), the reference's latest score and dominance rule
OLD = dict(update="sampled", rule="softmax", estimator="latest", ranking="dominance")


def _search(n=(3,), **kw):
    return MultinomialSearch(list(n), torch.Generator().manual_seed(0), **kw)


def test_dominance_hand_computed():
    counts = torch.tensor([1.0, 2.0, 2.0])
    scores = torch.tensor([0.9, 0.8, 0.95])
    # cand 0: fewer iterations than 1 and 2, beats 1 -> +1; cand 1: more than 0 with a lower score -> -1;
    # cand 2: more than 0 but a higher score -> 0
    assert MultinomialSearch.dominance(counts, scores).tolist() == [1.0, -1.0, 0.0]


def test_rank_delta_compares_visited_candidates_only():
    visits = torch.tensor([2.0, 1.0, 0.0, 3.0])
    scores = torch.tensor([0.5, 0.7, 0.9, 0.6])
    # cand 2 was never visited: it neither wins nor loses, and nobody is compared with it
    assert MultinomialSearch.rank_delta(visits, scores).tolist() == [-2.0, 2.0, 0.0, 0.0]


def test_reference_reading_moves_the_sampled_candidate_then_softmax():
    s = _search((3,), **OLD)
    s.counts[0] = torch.tensor([0.0, 2.0, 2.0])
    s.scores[0] = torch.tensor([0.0, 0.8, 0.95])
    s.update([0], 0.9)  # cand 0 now has count 1 < 2 and 0.9 > 0.8: it dominates cand 1
    expected = torch.softmax(torch.tensor([1 / 3 + 0.01, 1 / 3, 1 / 3], dtype=torch.float64), 0)
    assert torch.allclose(s.probs[0], expected)
    assert s.counts[0].tolist() == [1.0, 2.0, 2.0] and s.scores[0].tolist() == pytest.approx([0.9, 0.8, 0.95])


def test_softmax_of_probabilities_stays_near_uniform_whatever_the_evidence():
    s = _search((2,), **{**OLD, "update": "all"})
    for _ in range(200):  # conv always wins
        s.update([0], 1.0)
        s.update([1], 0.0)
    assert abs(float(s.probs[0][0]) - 0.5) < 0.01


def test_default_mean_estimator_and_additive_rule_hand_computed():
    s = _search((2,))
    s.update([0], 0.6)   # only cand 0 visited: nothing to compare, nothing moves
    assert s.probs[0].tolist() == [0.5, 0.5]
    s.update([1], 0.5)   # means 0.6 > 0.5: cand 0 +1, cand 1 -1, every candidate moves
    assert s.probs[0].tolist() == pytest.approx([0.51, 0.49])
    s.update([1], 0.8)   # cand 1's mean (0.5 + 0.8) / 2 = 0.65 now beats 0.6
    assert s.scores[0].tolist() == pytest.approx([0.6, 0.65])
    assert s.probs[0].tolist() == pytest.approx([0.50, 0.50])
    assert math.isclose(float(s.probs[0].sum()), 1.0)


def test_additive_rule_clamps_at_the_floor_and_renormalises():
    s = _search((2,), alpha=0.4, probs=[[0.7, 0.3]])
    s.update([0], 1.0)
    s.update([1], 0.0)  # p = (1.1, -0.1) -> clamped (1.1, 0.001) -> renormalised
    assert s.probs[0].tolist() == pytest.approx([1.1 / 1.101, 0.001 / 1.101])


def test_estimator_latest_overwrites():
    s = _search((2,), estimator="latest")
    s.update([0], 0.9)
    s.update([0], 0.1)
    assert float(s.scores[0][0]) == pytest.approx(0.1)


def test_sampling_is_reproducible_and_follows_probabilities():
    a, b = _search((4, 4)), _search((4, 4))
    assert [a.sample() for _ in range(5)] == [b.sample() for _ in range(5)]
    s = MultinomialSearch([2], torch.Generator().manual_seed(1), probs=[[0.0, 1.0]])
    assert all(s.sample() == [1] for _ in range(20))
    assert {tuple(s.sample(uniform=True)) for _ in range(40)} == {(0,), (1,)}


def test_state_dict_round_trip_continues_identically():
    a = _search((3, 2))
    for _ in range(3):
        a.update(a.sample(), 0.5)
    b = _search((3, 2), **OLD)
    b.load_state_dict(a.state_dict())
    assert (b.rule, b.estimator, b.ranking, b.update_mode) == ("additive", "mean", "mean", "all")
    for _ in range(4):
        sample = a.sample()
        assert sample == b.sample()
        a.update(sample, 0.7)
        b.update(sample, 0.7)
    assert all(torch.equal(x, y) for x, y in zip(a.probs, b.probs))


def test_best_and_bad_input():
    s = MultinomialSearch([3], torch.Generator(), probs=[[0.2, 0.5, 0.3]])
    assert s.best() == [1]
    with pytest.raises(ValueError):
        s.update([0, 1], 0.3)
    for bad in (dict(update="some"), dict(rule="x"), dict(estimator="x"), dict(ranking="x"), dict(alpha=0.0)):
        with pytest.raises(ValueError):
            MultinomialSearch([2], torch.Generator(), **bad)
    with pytest.raises(ValueError):
        MdenasConfig(samples_per_epoch=0)


def test_loop_centres_the_scores_of_an_epoch_and_skips_grace_epochs():
    config = MdenasConfig(epochs=3, samples_per_epoch=3, grace_epochs=1)
    search = config.new_search([2], torch.Generator().manual_seed(0))
    trained, scores = [], iter([0.2, 0.5, 0.8, 0.1, 0.1, 0.4])
    history = run_mdenas(search, config, lambda s: None, lambda s, e: trained.append(e),
                         lambda s: (next(scores), {}))
    assert trained == [0, 1, 2] and history[0]["grace"] and "samples" not in history[0]
    assert [x["score"] for x in history[1]["samples"]] == [0.2, 0.5, 0.8]
    assert float(search.visits[0].sum()) == 6  # 3 scored samples in each of the 2 epochs after the grace
    assert float(sum(search.sums[0])) == pytest.approx(0.0)  # every epoch's scores were centred


def test_simulated_supernet_the_informative_search_finds_conv():
    # the check of the search issue: 30 epochs, one sample each, 5 seeds, score +0.1 from all-skip to
    # all-conv, noise 0.005; conv most probable on >= 13 of 18 choice points, largest p >= 0.6
    config = MdenasConfig(epochs=30)
    result = simulate_seeds(config, range(5))
    assert result["conv_most_probable"] >= 13 and result["max_p"] >= 0.6
    old = simulate_seeds(reference(config), range(5))
    assert old["max_p"] < 0.52  # the softmax of probabilities never leaves uniform


def test_simulated_supernet_several_samples_per_epoch_resist_drift():
    drifting = SimulatedSupernet(drift=0.002)
    result = simulate_seeds(MdenasConfig(epochs=8, samples_per_epoch=4, grace_epochs=1), range(5), drifting)
    assert result["conv_most_probable"] >= 13
