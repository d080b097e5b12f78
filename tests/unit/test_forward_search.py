"""The forward-only search: the base genotype is always a candidate, candidates share their calibration,
and the choice is made on the second split."""

import random

import pytest
import torch

from ragstereo.data.benchmarks import load_benchmark
from ragstereo.nn.genotype import BASE_GENOTYPE, Genotype, skip_count
from ragstereo.continual.presets import get_preset
from ragstereo.search.cells import SearchConfig, search_cells
from ragstereo.search.forward import candidate_genotypes


def test_candidates_start_with_the_base_and_are_distinct_under_the_cap():
    candidates = candidate_genotypes(24, random.Random(0), max_skip=2)
    assert candidates[0] == BASE_GENOTYPE and len(set(candidates)) == 24
    assert all(skip_count(g, part) <= 2 for g in candidates for part in ("feature", "matching"))


@pytest.mark.slow
def test_forward_search_scores_the_base_and_chooses_on_the_second_split():
    preset = get_preset("smoke")
    scene = load_benchmark("synthetic-weather", preset="smoke", progress=False)[0]
    config = SearchConfig(method="forward", epochs=1, steps_per_epoch=1, candidates=4, rescore=2, calibration_pairs=1)
    val = list(scene.val) + list(scene.train[-2:])  # two splits of held-out pairs
    torch.manual_seed(0)  # the pool's initial weights (the CLI seeds a run the same way)
    genotype, log, pool = search_cells(scene.train[:-2], val, preset.net, preset.train, config, torch.device("cpu"), 0,
                                       progress=False)
    assert log["method"] == "forward" and log["candidates"][0]["base"] and len(log["candidates"]) == 4
    assert Genotype.from_dict(log["candidates"][0]["genotype"]) == BASE_GENOTYPE
    rescored = [c for c in log["candidates"] if "rescore_epe" in c]
    assert len(rescored) == 2
    best = min(rescored, key=lambda c: c["rescore_epe"])
    assert Genotype.from_dict(best["genotype"]) == genotype == pool.path
    # the same seed makes the same search
    torch.manual_seed(0)
    again, log2, _ = search_cells(scene.train[:-2], val, preset.net, preset.train, config, torch.device("cpu"), 0,
                                  progress=False)
    assert again == genotype and [c["epe"] for c in log2["candidates"]] == [c["epe"] for c in log["candidates"]]


def test_an_unknown_search_method_is_refused():
    with pytest.raises(ValueError, match="search method"):
        SearchConfig(method="darts")


def test_the_search_plot_draws_a_forward_search(tmp_path):
    import json

    from ragstereo.analysis.search_plots import plot_search

    (tmp_path / "scenes").mkdir()
    candidates = [{"genotype": BASE_GENOTYPE.to_dict(), "base": k == 0, "epe": 2.0 + 0.1 * k, "d1": 0.1}
                  for k in range(4)]
    log = {"scene": "cloudy", "search": {"method": "forward", "candidates": candidates, "chosen": 2}, "growth": None}
    (tmp_path / "scenes" / "0-cloudy.json").write_text(json.dumps(log))
    assert plot_search(tmp_path, tmp_path / "search.png") and (tmp_path / "search.png").stat().st_size > 1000


@pytest.mark.slow
def test_mdenas_with_epe_scoring_scores_every_sample_by_the_shared_calibration():
    from ragstereo.search.forward import score_path
    from ragstereo.search.cells import sample_genotype
    from ragstereo.train.trainer import eval_batches

    preset = get_preset("smoke")
    scene = load_benchmark("synthetic-weather", preset="smoke", progress=False)[0]
    config = SearchConfig(epochs=2, steps_per_epoch=1, grace_epochs=1, samples_per_epoch=2, scoring="epe",
                          calibration_pairs=1)
    torch.manual_seed(0)
    genotype, log, pool = search_cells(scene.train, scene.val, preset.net, preset.train, config, torch.device("cpu"),
                                       0, progress=False)
    (scored,) = [e for e in log["epochs"] if not e.get("grace")]
    assert len(scored["samples"]) == 2
    shared = list(eval_batches(list(scene.train)[:1], preset.train.eval_batch))
    for entry in scored["samples"]:  # each score is minus the path's EPE on every held-out pair, recomputable
        assert entry["score"] == -entry["val_epe"]
        again = score_path(pool, sample_genotype(entry["sample"]), shared, list(scene.val), torch.device("cpu"),
                           preset.train.eval_batch)
        assert again["epe"] == pytest.approx(entry["val_epe"], abs=1e-6)
    with pytest.raises(ValueError, match="search scoring"):
        SearchConfig(scoring="accuracy")
