"""``ragstereo study``: the paper's tables out of runs of ``ragstereo run`` (smoke preset, tiny)."""

import json
from types import SimpleNamespace

import pytest
import yaml

from ragstereo.cli import main
from ragstereo.analysis.studies import ABLATION, REUSABILITY, difficulty_orders

TWO_SCENES = "--order cloudy,rainy"  # what the tables need (a scene that grows on another) at half the runs' cost


@pytest.mark.slow
def test_study_ablation_runs_every_variant_and_has_the_papers_rows(tmp_path, capsys):
    out = tmp_path / "ablation"
    study = ["study", "ablation", "--preset", "smoke", "--steps", "1", "--out", str(out), "--device", "cpu",
             "--run-options", TWO_SCENES]
    assert main(study) == 0
    table = (out / "study.md").read_text()
    # the paper's six rows: cells search / Fea. Net grow / Mat. Net grow
    for row in ("| - | - | - |", "| yes | - | - |", "| yes | yes | - |", "| yes | - | yes |", "| - | yes | yes |",
                "| yes | yes | yes |"):
        assert row in table
    assert "cloudy EPE / D1 (%)" in table and "# param (M)" in table
    data = json.loads((out / "study.json").read_text())
    assert [v["name"] for v in data["variants"]] == [v.name for v in ABLATION]
    for v in data["variants"]:
        results = json.loads((out / v["name"] / "results.json").read_text())
        assert v["fae_epe"] == pytest.approx(results["fae"]["epe"])  # the table comes from the runs
    separate = json.loads((out / "fixed-separate" / "results.json").read_text())
    assert separate["arr"] == 0.0  # no growth: a network per scene
    config = yaml.safe_load((out / "searched-grow-feature" / "config.yaml").read_text())
    assert config["settings"]["growth"]["parts"] == ["feature"] and config["method"] == "rag"
    assert (out / "study.png").stat().st_size > 1000 and (out / "pareto.png").stat().st_size > 1000
    # run again: every variant is a finished run, reused, and the table is the same
    assert main(study) == 0
    assert (out / "study.md").read_text() == table


@pytest.mark.slow
def test_study_reusability_has_a_sub_table_per_factor(tmp_path):
    out = tmp_path / "reuse"
    assert main(["study", "reusability", "--preset", "smoke", "--steps", "1", "--out", str(out),
                 "--device", "cpu", "--run-options", f"--guard-steps 2 --grace-epochs 0 {TWO_SCENES}"]) == 0
    table = (out / "study.md").read_text()
    for variant in ("default", "c0-20"):  # every variant ran with the options, beside its own flags
        settings = yaml.safe_load((out / variant / "config.yaml").read_text())["settings"]
        assert settings["search"]["guard_steps"] == 2 and settings["growth"]["grace_epochs"] == 0
    assert settings["growth"]["c0"] == 20
    assert json.loads((out / "study.json").read_text())["run_options"] == f"--guard-steps 2 --grace-epochs 0 {TWO_SCENES}"
    for factor in ("**c0**", "**gamma**", "**validation score**", "**target phi**"):
        assert factor in table
    for row in ("| 0 |", "| 10 (default) |", "| 20 |", "| 1 (default) |", "| 2 (the paper's) |", "| 5 |", "| Phi/3 |",
                "| Phi/2 (default) |", "| Phi |", "| eq. 5 (1 - sigma) |", "| eq. 9 (ours) (default) |"):
        assert row in table
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == sorted(v.name for v in REUSABILITY)


def test_difficulty_orders_sort_scenes_by_their_single_scene_error():
    nan = float("nan")
    probe = [SimpleNamespace(scenes=["a", "b", "c"], epe=[[2.0, nan, nan], [2.0, 1.0, nan], [2.0, 1.0, 3.0]]),
             SimpleNamespace(scenes=["a", "b", "c"], epe=[[1.0, nan, nan], [1.0, 2.0, nan], [1.0, 2.0, 4.0]])]
    error, (easy, hard) = difficulty_orders(probe)
    assert error == {"a": 1.5, "b": 1.5, "c": 3.5}
    assert easy.flags == ("--order", "a,b,c") and hard.flags == ("--order", "c,b,a")


def test_study_list_and_bad_names(capsys):
    assert main(["study", "--list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in ("ablation", "reusability", "task-order", "permutations"))
    with pytest.raises(SystemExit):
        main(["study", "nonsense"])
    assert main(["study", "ablation", "--seeds", "1,1", "--preset", "smoke"]) == 2


@pytest.mark.slow
def test_study_unseen_compares_routing_online_adaptation_and_learn(tmp_path):
    out = tmp_path / "unseen"
    assert main(["study", "unseen", "--preset", "smoke", "--steps", "1", "--out", str(out), "--device", "cpu"]) == 0
    rows = json.loads((out / "study.json").read_text())["rows"]
    assert list(rows) == ["routed, no adaptation", "online adaptation (mad)", "online adaptation (full)",
                          "learn the scene, then route"]
    assert rows["online adaptation (mad)"]["online EPE"] > 0 and rows["learn the scene, then route"]["unseen (own path)"]
    # learning the night scene leaves every old scene's path as it was; adapting in place need not
    for scene in ("cloudy", "foggy", "rainy", "sunny"):
        assert rows["learn the scene, then route"][scene] == rows["routed, no adaptation"][scene]
    manifest = json.loads((out / "learn" / "model" / "manifest.json").read_text())
    assert manifest["model"]["scenes"][-1] == "night"
    streamed = json.loads((out / "learn" / "stream" / "summary.json").read_text())  # by the model that learned it
    test_frames = (out / "frames" / "night-test.txt").read_text().splitlines()
    assert streamed["scenes"][-1] == "night" and streamed["frames"] == len(test_frames)
    assert "| online adaptation (full) |" in (out / "study.md").read_text()
