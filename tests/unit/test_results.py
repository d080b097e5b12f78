"""RunResults: the typed results.json, its byte-identical round trip and what it refuses."""

import json
import math

import pytest

from ragstereo.continual.runner import summarise
from ragstereo.core.results import RunResults, format_results


def _results(**extra) -> RunResults:
    routed = {"scene-router": {"epe": [[1.0], [1.5, 2.0]], "d1": [[0.1], [0.2, 0.3]], "confusion": [[3, 1], [0, 4]]},
              "expert-gate": {"epe": [[1.0], [1.6, 2.2]], "d1": [[0.1], [0.2, 0.4]], "confusion": [[2, 2], [1, 3]]}}
    return summarise("synthetic-weather", "rag", "smoke", ["cloudy", "foggy"], [[1.0], [1.5, 2.0]],
                     [[0.1], [0.2, 0.3]], {"total": 10, "per_scene": [6, 7], "reused": [0, 3]},
                     {"total": 12.0, "cpu_total": 20.0}, routed, seed=3, environment={"threads": 2}, **extra)


def test_summarise_fills_the_matrices_and_the_figures():
    r = _results()
    assert math.isnan(r.epe[0][1]) and r.last_epe == [1.5, 2.0] and r.last_d1 == [0.2, 0.3]
    assert r.fae.epe == pytest.approx(1.75) and r.bwt.epe == pytest.approx(0.5)
    assert r.routing.default.accuracy == pytest.approx(7 / 8) and r.routing.accuracy == r.routing.default.accuracy
    assert r.routing.routers["expert-gate"].fae.epe == pytest.approx(1.9)
    assert r.setting() == ("synthetic-weather", "smoke", ["cloudy", "foggy"], "supervised", "stereo")
    assert "FAE EPE 1.750 px" in format_results(r) and "routed by expert-gate: accuracy 62.5 %" in format_results(r)


def test_round_trip_gives_the_file_back_byte_for_byte(tmp_path):
    r = _results()
    r.write(tmp_path / "results.json")
    first = (tmp_path / "results.json").read_text()
    back = RunResults.read(tmp_path)
    assert back.routing.routers["scene-router"].confusion == [[3, 1], [0, 4]] and back.seed == 3
    back.write(tmp_path / "results.json")
    assert (tmp_path / "results.json").read_text() == first
    assert list(json.loads(first)) == ["benchmark", "method", "preset", "scenes", "epe", "d1", "fae", "bwt", "arr",
                                       "params", "routing", "seconds", "supervision", "seed", "environment", "task",
                                       "depth", "detection", "metric"]
    assert json.loads(first)["metric"] == {"epe": "EPE (px)", "d1": "D1 (share of pixels)"}


def test_not_continual_has_no_backward_transfer():
    assert _results(continual=False).bwt is None


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("fae"), "no fae"),
    (lambda d: d.update(epe=[[1.0]]), "2 x 2 matrix"),
    (lambda d: d.update(epe="x"), "must be a list"),
    (lambda d: d["epe"][1].__setitem__(0, "a"), "not a number"),
    (lambda d: d.update(params=[1]), "params must hold"),
    (lambda d: d.update(colour="blue"), "unknown key 'colour'"),
])
def test_malformed_results_are_refused_naming_what(tmp_path, change, message):
    data = _results().to_dict()
    change(data)
    with pytest.raises(ValueError, match=message):
        RunResults.from_dict(data, "here")
    (tmp_path / "results.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="a JSON object"):
        RunResults.read(tmp_path)
    with pytest.raises(FileNotFoundError):
        RunResults.read(tmp_path / "nowhere")
