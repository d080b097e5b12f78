import math

import pytest
import torch

from ragstereo.search.mdenas import MultinomialSearch


def _search(n=(3,), **kw):
    return MultinomialSearch(list(n), torch.Generator().manual_seed(0), **kw)


def test_dominance_hand_computed():
    counts = torch.tensor([1.0, 2.0, 2.0])
    scores = torch.tensor([0.9, 0.8, 0.95])
    # cand 0: fewer iterations than 1 and 2, beats 1 -> +1; cand 1: more than 0 with a lower score -> -1;
    # cand 2: more than 0 but a higher score -> 0
    assert MultinomialSearch.dominance(counts, scores).tolist() == [1.0, -1.0, 0.0]


def test_update_moves_the_sampled_candidate_then_softmax():
    s = _search((3,))
    s.counts[0] = torch.tensor([0.0, 2.0, 2.0])
    s.scores[0] = torch.tensor([0.0, 0.8, 0.95])
    s.update([0], 0.9)  # cand 0 now has count 1 < 2 and 0.9 > 0.8: it dominates cand 1
    p = torch.tensor([1 / 3 + 0.01, 1 / 3, 1 / 3], dtype=torch.float64)
    expected = torch.softmax(p, 0)
    assert torch.allclose(s.probs[0], expected)
    assert s.counts[0].tolist() == [1.0, 2.0, 2.0] and s.scores[0].tolist() == pytest.approx([0.9, 0.8, 0.95])


def test_update_all_moves_every_candidate():
    s = _search((3,), update="all")
    s.counts[0] = torch.tensor([0.0, 2.0, 2.0])
    s.scores[0] = torch.tensor([0.0, 0.8, 0.95])
    s.update([0], 0.9)
    p = torch.tensor([1 / 3 + 0.01, 1 / 3 - 0.01, 1 / 3], dtype=torch.float64)
    assert torch.allclose(s.probs[0], torch.softmax(p, 0))
    assert math.isclose(float(s.probs[0].sum()), 1.0)


def test_no_change_without_dominance():
    s = _search((2,))
    s.update([0], 0.5)  # counts (1, 0): cand 0 has more iterations but a higher score: no one dominates
    assert torch.allclose(s.probs[0], torch.tensor([0.5, 0.5], dtype=torch.float64))


def test_sampling_is_reproducible_and_follows_probabilities():
    a, b = _search((4, 4)), _search((4, 4))
    assert [a.sample() for _ in range(5)] == [b.sample() for _ in range(5)]
    s = MultinomialSearch([2], torch.Generator().manual_seed(1), probs=[[0.0, 1.0]])
    assert all(s.sample() == [1] for _ in range(20))


def test_state_dict_round_trip_continues_identically():
    a = _search((3, 2))
    for _ in range(3):
        a.update(a.sample(), 0.5)
    b = _search((3, 2))
    b.load_state_dict(a.state_dict())
    assert [a.sample() for _ in range(4)] == [b.sample() for _ in range(4)]
    assert all(torch.equal(x, y) for x, y in zip(a.probs, b.probs))


def test_best_and_bad_input():
    s = MultinomialSearch([3], torch.Generator(), probs=[[0.2, 0.5, 0.3]])
    assert s.best() == [1]
    with pytest.raises(ValueError):
        s.update([0, 1], 0.3)
    with pytest.raises(ValueError):
        MultinomialSearch([2], torch.Generator(), update="some")
