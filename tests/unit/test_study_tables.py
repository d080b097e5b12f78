"""The study tables from results alone (no runs): router, task-order, permutations, growth-trend."""

import json

import pytest

from ragstereo.continual.runner import summarise
from ragstereo.analysis.studies import GROWTH_TREND, ROUTER, Variant, static_variants, write_study


def _results(fae_shift=0.0, seed=0, scenes=("cloudy", "foggy")):
    routed = {"scene-router": {"epe": [[1.0], [1.5, 2.0]], "d1": [[0.1], [0.2, 0.3]], "confusion": [[3, 1], [0, 4]]},
              "expert-gate": {"epe": [[1.0], [1.6, 2.2]], "d1": [[0.1], [0.2, 0.4]], "confusion": [[2, 2], [1, 3]]}}
    return summarise("synthetic-weather", "rag", "smoke", list(scenes), [[1.0], [1.5 + fae_shift, 2.0]],
                     [[0.1], [0.2, 0.3]], {"total": 10, "per_scene": [6, 7], "reused": [0, 3]}, {"total": 1.0}, routed,
                     seed=seed)


def test_router_table_has_each_router_per_scene_beside_the_oracle(tmp_path):
    results = {v.name: [_results(0.0, 0), _results(0.2, 1)] for v in ROUTER}
    text = write_study(tmp_path, "router", ROUTER, results, {"seeds": [0, 1]}).read_text()
    assert "| oracle (true scene) | 100 | 100 | 100 | 1.800 ± 0.071 |" in text  # seeds: 1.75 and 1.85
    assert "| scene-router | 75.0 | 100.0 | 87.5 | 1.750 |" in text and "| expert-gate | 50.0 | 75.0 | 62.5 |" in text
    assert "|\n\n| rag-log-similarity: path chosen by |" in text  # one table per variant
    data = json.loads((tmp_path / "study.json").read_text())
    assert data["variants"][1]["flags"] == ["--router-similarity", "log"] and data["variants"][0]["seeds"] == [0, 1]


def test_order_tables_and_permutations():
    variants = static_variants("permutations", ["a", "b", "c"])
    assert len(variants) == 6 and variants[0].flags == ("--order", "a,b,c") and variants[-1].flags == ("--order", "c,b,a")
    given = static_variants("task-order", ["a", "b"])
    assert [v.name for v in given] == ["single", "given"] and given[1].flags == ("--order", "a,b")
    with pytest.raises(ValueError, match="unknown study"):
        static_variants("nonsense", [])


def test_order_and_growth_tables(tmp_path):
    variants = [Variant("x", ("--order", "cloudy,foggy"), {"order": "x"}), Variant("y", (), {"order": "y"}),
                Variant("z", (), {"order": "z"})]
    results = {"x": [_results(0.0)], "y": [_results(0.4)], "z": [_results(0.2)]}
    text = write_study(tmp_path, "permutations", variants, results, {"seeds": [0]}).read_text()
    assert "| x | 1.750 |" in text and "Over the 3 orders: FAE EPE 1.850 ± 0.100 px (min 1.750, max 1.950)" in text
    trend = write_study(tmp_path, "growth-trend", GROWTH_TREND,
                        {v.name: [_results()] for v in GROWTH_TREND}, {"seeds": [0]}).read_text()
    assert "| rag | 6 / 0 | 4 / 3 |" in trend


def test_repetition_table_gives_each_returning_scenes_reuse(tmp_path):
    from ragstereo.analysis.studies import REPETITION

    assert all(v.flags[:2] == ("--benchmark", "synthetic-repeat") for v in REPETITION)
    results = {v.name: [_results()] for v in REPETITION}
    text = write_study(tmp_path, "repetition", REPETITION, results, {"seeds": [0]}).read_text()
    assert "| rag | 1.500 | 2.000 | 1.750 |" in text and "| 42.9 |" in text  # foggy: 3 of 7 parameters reused


def test_the_reusability_study_names_the_growth_defaults_it_runs_around():
    # the study's labels are written out (studies.py stays free of torch); they must follow GrowthConfig's defaults
    from ragstereo.analysis.studies import REUSABILITY, REUSABILITY_DEFAULTS
    from ragstereo.search.growth import GrowthConfig

    growth = GrowthConfig()
    assert REUSABILITY_DEFAULTS["c0"] == f"{growth.c0:g}" and REUSABILITY_DEFAULTS["gamma"] == f"{growth.gamma:g}"
    assert growth.score == "reuse" and growth.phi_ratio == 0.5  # "eq. 9 (ours)", "Phi/2"
    default = next(v for v in REUSABILITY if v.name == "default")
    assert default.label["value"] == f"c0 {growth.c0:g}, gamma {growth.gamma:g}, eq. 9, Phi/2"
    values = {v.label["value"] for v in REUSABILITY if v.label.get("factor") == "gamma"}
    assert REUSABILITY_DEFAULTS["gamma"] not in {value.split()[0] for value in values}  # no variant repeats the default
