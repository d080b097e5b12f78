"""Several seeds: `compare --seeds` and `run --seeds` fold runs into mean ± std with verdicts;
the same seed and thread count give the same results."""

import pytest
import json

import torch

from ragstereo.cli import main


@pytest.mark.slow
def test_compare_over_seeds_writes_spread_and_verdicts(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "--preset", "smoke", "--seeds", "0,1", "--methods", "rag,finetune", "--out", str(out),
            "--steps", "2", "--no-sgbm"]
    assert main(args) == 0
    runs = {(m, s): json.loads((out / m / f"seed{s}" / "results.json").read_text())
            for m in ("rag", "finetune") for s in (0, 1)}
    assert {r["seed"] for r in runs.values()} == {0, 1}
    # each seed rendered its own benchmark: the same method differs between seeds
    assert runs[("finetune", 0)]["epe"] != runs[("finetune", 1)]["epe"]
    data = json.loads((out / "comparison.json").read_text())
    rows = {r["method"]: r for r in data["rows"]}
    fae = [runs[("rag", s)]["fae"]["epe"] for s in (0, 1)]
    assert rows["rag"]["n"] == 2 and rows["rag"]["fae_epe"] == sum(fae) / 2
    assert abs(rows["rag"]["std"]["fae_epe"] - abs(fae[0] - fae[1]) / 2 ** 0.5) < 1e-12
    assert rows["rag"]["per_seed"]["fae_epe"] == {"0": fae[0], "1": fae[1]}
    pair = data["statistics"]["pairs"][0]
    assert (pair["a"], pair["b"], pair["seeds"], pair["df"]) == ("rag", "finetune", [0, 1], 1)
    text = (out / "comparison.md").read_text()
    assert " ± " in text and "Which differences hold" in text and pair["verdict"] in text
    for name in ("last_row.png", "matrices.png", "fae_per_seed.png"):
        assert (out / name).stat().st_size > 1000
    capsys.readouterr()
    assert main(args) == 0  # every run is reused
    assert capsys.readouterr().out.count("reusing") == 4


@pytest.mark.slow
def test_same_seed_same_threads_same_results_and_the_environment_is_recorded(tmp_path):
    threads = torch.get_num_threads()
    for name in ("a", "b"):
        assert main(["run", "--preset", "smoke", "--method", "rag", "--out", str(tmp_path / name)]) == 0
    a, b = (json.loads((tmp_path / n / "results.json").read_text()) for n in ("a", "b"))
    assert a["epe"] == b["epe"] and a["d1"] == b["d1"] and a["routing"] == b["routing"]
    env = a["environment"]
    assert env["threads"] == threads and env["torch"] == torch.__version__ and "commit" in env


@pytest.mark.slow
def test_report_folds_runs_that_differ_only_by_seed(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--preset", "smoke", "--method", "finetune", "--seeds", "0,1", "--steps", "2",
                 "--out", str(out)]) == 0
    assert (out / "comparison.md").is_file()
    assert main(["report", str(out / "seed0"), str(out / "seed1"), "--out", str(tmp_path / "rep")]) == 0
    rows = json.loads((tmp_path / "rep" / "comparison.json").read_text())["rows"]
    assert [(r["method"], r["n"]) for r in rows] == [("finetune", 2)]
