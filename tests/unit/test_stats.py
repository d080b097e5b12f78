import math

import pytest

from ragstereo.core.seeds import fold, group, parse_seeds
from ragstereo.core.stats import best_and_ties, paired_t, pair_verdicts, summary, t_two_sided_p, verdict


def test_t_distribution_against_closed_forms():
    for t in (0.3, 1.0, 2.5, 12.0):
        assert t_two_sided_p(t, 1) == pytest.approx(1 - 2 * math.atan(t) / math.pi, rel=1e-9)  # Cauchy
        assert t_two_sided_p(t, 2) == pytest.approx(1 - t / math.sqrt(2 + t * t), rel=1e-9)
    assert t_two_sided_p(0.0, 5) == pytest.approx(1.0)
    assert t_two_sided_p(1.96, 10_000) == pytest.approx(0.05, abs=2e-4)  # the normal limit


def test_paired_t_hand_computed():
    a, b = [1.9, 1.7, 2.0], [1.5, 1.6, 1.55]
    # d = 0.40, 0.10, 0.45: mean 0.31667, sample std 0.18930, t = mean / (std / sqrt 3)
    r = paired_t(a, b)
    d = [0.40, 0.10, 0.45]
    mean = sum(d) / 3
    std = math.sqrt(sum((x - mean) ** 2 for x in d) / 2)
    assert r["t"] == pytest.approx(mean / (std / math.sqrt(3)))
    assert r["t"] == pytest.approx(2.8975, abs=1e-4)
    assert r["p"] == pytest.approx(1 - r["t"] / math.sqrt(2 + r["t"] ** 2))  # df 2 closed form: 0.1013
    assert r["df"] == 2


def test_verdicts_identical_consistent_and_one_seed():
    same = {0: 1.5, 1: 1.7, 2: 1.6}
    assert verdict(same, dict(same))["verdict"] == "not resolved"
    worse = {s: v + 0.3 + 0.001 * s for s, v in same.items()}
    assert verdict(worse, same)["resolved"]
    assert verdict({0: 1.0}, {0: 2.0})["verdict"] == "not resolved (one seed)"
    # only shared seeds pair
    v = verdict({0: 1.0, 1: 1.2, 5: 9.0}, {0: 1.1, 1: 1.3, 2: 0.0})
    assert v["seeds"] == [0, 1] and v["mean_diff"] == pytest.approx(-0.1)
    best, ties = best_and_ties({"a": same, "b": worse, "c": {0: 1.55, 1: 1.6, 2: 1.7}})
    assert best == "a" and ties == ["c"]
    assert [(p["a"], p["b"]) for p in pair_verdicts({"a": same, "b": worse, "c": same})] == \
        [("a", "b"), ("a", "c"), ("b", "c")]


def test_summary_fold_and_seed_parsing():
    assert summary([1.0, 2.0, 3.0]) == {"mean": 2.0, "std": 1.0, "n": 3}
    assert summary([4.0]) == {"mean": 4.0, "std": None, "n": 1}
    row = lambda fae, last: {"method": "m", "fae_epe": fae, "fae_d1": 0.1, "bwt_epe": None, "last_epe": last,
                             "last_d1": [0.1, 0.2], "scenes": ["a", "b"]}
    folded = fold([row(1.0, [1.0, 2.0]), row(2.0, [3.0, 2.0])], [0, 4])
    assert folded["fae_epe"] == 1.5 and folded["std"]["fae_epe"] == pytest.approx(math.sqrt(0.5))
    assert folded["bwt_epe"] is None and folded["per_seed"]["fae_epe"] == {0: 1.0, 4: 2.0}
    assert folded["last_epe"] == [2.0, 2.0] and folded["n"] == 2 and folded["seeds"] == [0, 4]
    assert parse_seeds("0, 1,2") == [0, 1, 2]
    for bad in ("", "0,0", "a", "-1"):
        with pytest.raises(ValueError):
            parse_seeds(bad)
    assert group(["a", "b", "a"], [0, 0, 1]) == {"a": [0, 2], "b": [1]}
    with pytest.raises(ValueError):
        group(["a", "a"], [3, 3])


def test_derive_seed_is_fixed_distinct_and_nested_without_collisions():
    from ragstereo.core.seeds import derive_seed

    # a known answer: the scheme must not drift, or every run's numbers move
    assert derive_seed(0, 0, "train") == derive_seed(0, 0, "train")
    assert derive_seed(0, 0, "train") == int.from_bytes(
        __import__("hashlib").blake2b(b"0/0/train", digest_size=8).digest(), "little") >> 1
    # the collisions of the old scheme: run 1 scene 0 against run 0 scene 1 (seed + index), and a
    # stream's calibration (seed + 1) against the next scene's training
    assert derive_seed(1, 0, "train") != derive_seed(0, 1, "train")
    assert derive_seed(derive_seed(0, 0, "search"), "calibrate") != derive_seed(0, 1, "search")
    seeds = {derive_seed(run, scene, phase) for run in range(5) for scene in range(20)
             for phase in ("search", "growth", "train", "proxy", "fisher", "router", "global")}
    assert len(seeds) == 5 * 20 * 7 and all(0 <= s < 2 ** 63 for s in seeds)
    for bad in ((), ("a/b",), (1.5,), (True,)):
        with pytest.raises(ValueError):
            derive_seed(*bad)
