"""`ragstereo compare` and `ragstereo report` on the smoke preset."""

import pytest
import json

from ragstereo.cli import main


@pytest.mark.slow
def test_compare_runs_methods_reuses_them_and_writes_the_table(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "--preset", "smoke", "--methods", "finetune,joint", "--out", str(out), "--steps", "2"]
    assert main(args) == 0
    data = json.loads((out / "comparison.json").read_text())
    rows = {r["method"]: r for r in data["rows"]}
    assert set(rows) >= {"finetune", "joint"}
    assert rows["joint"]["bwt_epe"] is None and rows["finetune"]["bwt_epe"] is not None
    fin = json.loads((out / "finetune" / "results.json").read_text())
    assert rows["finetune"]["fae_epe"] == fin["fae"]["epe"] and rows["finetune"]["last_epe"] == fin["epe"][-1]
    text = (out / "comparison.md").read_text()
    assert "| finetune |" in text and "FAE EPE (px)" in text and "CPU time (s)" in text
    assert 0 < rows["finetune"]["cpu_seconds"] and fin["seconds"]["cpu_total"] == rows["finetune"]["cpu_seconds"]
    for name in ("last_row.png", "matrices.png", "pareto.png"):
        assert (out / name).stat().st_size > 1000
    capsys.readouterr()
    assert main(args) == 0
    assert "finetune: reusing" in capsys.readouterr().out

    assert main(["report", str(out / "finetune")]) == 0
    assert "| finetune |" in (out / "finetune" / "report.md").read_text()
    assert (out / "finetune" / "matrix.png").is_file()


def test_compare_and_report_reject_bad_input(tmp_path, capsys):
    assert main(["compare", "--preset", "smoke", "--methods", "rag,nope", "--out", str(tmp_path / "c")]) == 2
    assert "unknown methods ['nope']" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "no results.json" in capsys.readouterr().err


@pytest.mark.slow
def test_report_compares_finished_runs_and_names_repeated_methods_by_folder(tmp_path, capsys):
    import shutil

    out = tmp_path / "cmp"
    assert main(["compare", "--preset", "smoke", "--methods", "finetune", "--out", str(out), "--steps", "2",
                 "--no-sgbm"]) == 0
    shutil.copytree(out / "finetune", tmp_path / "finetune-again")
    assert main(["report", str(out / "finetune"), str(tmp_path / "finetune-again")]) == 2
    assert "pass --out" in capsys.readouterr().err

    assert main(["report", str(out / "finetune"), str(tmp_path / "finetune-again"), "--out", str(tmp_path / "abl")]) == 0
    data = json.loads((tmp_path / "abl" / "comparison.json").read_text())
    assert [r["method"] for r in data["rows"]] == ["finetune", "finetune-again"]
    assert data["rows"][0]["fae_epe"] == data["rows"][1]["fae_epe"]
    assert "| finetune-again |" in (tmp_path / "abl" / "comparison.md").read_text()

    other = json.loads((tmp_path / "finetune-again" / "results.json").read_text())
    other["preset"] = "cpu"
    (tmp_path / "finetune-again" / "results.json").write_text(json.dumps(other))
    assert main(["report", str(out / "finetune"), str(tmp_path / "finetune-again"), "--out", str(tmp_path / "x")]) == 2
    assert "differ in benchmark, preset" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
