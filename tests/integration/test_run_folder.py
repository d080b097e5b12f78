"""One writer per run folder, and a resume only with the settings the run started with."""

import json
import os
import subprocess
import sys

import pytest
import yaml

from ragstereo.cli import main
from ragstereo.core.locks import folder_lock


def test_a_second_run_on_a_busy_folder_exits_2_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "run"
    with folder_lock(out):
        code = main(["run", "--method", "finetune", "--preset", "smoke", "--steps", "1", "--out", str(out)])
    assert code == 2
    assert f"in use by process {os.getpid()}" in capsys.readouterr().err
    assert not (out / "results.json").exists() and not (out / "config.yaml").exists()


def test_the_lock_dies_with_its_process(tmp_path):
    out = tmp_path / "run"
    code = f"from ragstereo.core.locks import folder_lock\nwith folder_lock({str(out)!r}):\n    print('held', flush=True)\n" \
           "    import time; time.sleep(30)"
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    try:
        try:
            with folder_lock(out):
                raise AssertionError("a held lock was granted twice")
        except RuntimeError as exc:
            assert str(holder.pid) in str(exc)
    finally:
        holder.kill()
        holder.wait()
    with folder_lock(out):  # the killed holder left no stale lock
        pass


def test_resume_refuses_other_settings_and_keeps_the_config(tmp_path, capsys):
    out = tmp_path / "run"
    base = ["run", "--method", "finetune", "--preset", "smoke", "--out", str(out)]
    assert main(base + ["--steps", "1"]) == 0
    before = (out / "config.yaml").read_text()
    assert yaml.safe_load(before)["settings"]["train"]["steps"] == 1
    assert main(base + ["--steps", "2"]) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "settings.train.steps" in err
    assert (out / "config.yaml").read_text() == before
    assert main(base + ["--steps", "1"]) == 0  # the same settings resume (here: nothing left to do)


def test_resume_refuses_a_run_of_code_that_computes_differently(tmp_path, capsys, monkeypatch):
    from ragstereo.continual import runner

    out = tmp_path / "run"
    base = ["run", "--method", "finetune", "--preset", "smoke", "--steps", "1", "--out", str(out)]
    assert main(base) == 0
    saved = json.loads((out / "model" / "manifest.json").read_text())["run"]["numerics"]
    assert saved == runner.NUMERICS
    monkeypatch.setattr(runner, "NUMERICS", saved + 1)
    assert main(base) == 2
    assert f"numerics version {saved}, this one {saved + 1}" in capsys.readouterr().err


@pytest.mark.parametrize("option,value", [("--gamma", "nan"), ("--gamma", "0"), ("--c0", "-1"), ("--c0", "inf"),
                                          ("--phi-ratio", "-0.5"), ("--search-samples", "0"), ("--steps", "x")])
def test_out_of_range_numbers_are_refused_before_anything_runs(tmp_path, capsys, option, value):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--preset", "smoke", option, value, "--out", str(tmp_path / "r")])
    assert exit_.value.code == 2 and option in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_file_where_the_run_folder_should_be_is_named(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    assert main(["run", "--preset", "smoke", "--steps", "1", "--out", str(tmp_path / "afile")]) == 2
    assert f"{tmp_path / 'afile'}: a file stands where a folder is needed" in capsys.readouterr().err


def test_report_names_a_garbage_results_file(tmp_path, capsys):
    run = tmp_path / "r"
    run.mkdir()
    (run / "results.json").write_text("{oops")
    assert main(["report", str(run)]) == 2
    assert f"{run / 'results.json'}: not a results file" in capsys.readouterr().err
    (run / "results.json").write_text('{"method": "rag"}')
    assert main(["report", str(run)]) == 2
    assert "not a results file (no benchmark" in capsys.readouterr().err


@pytest.mark.slow
def test_a_run_repeats_from_its_config_file_and_flags_override_it(tmp_path, capsys):
    first = tmp_path / "first"
    assert main(["run", "--method", "finetune", "--preset", "smoke", "--steps", "1", "--seed", "3",
                 "--out", str(first)]) == 0
    config = first / "config.yaml"
    again = tmp_path / "again"
    assert main(["run", "--config", str(config), "--out", str(again)]) == 0
    a, b = (json.loads((d / "results.json").read_text()) for d in (first, again))
    assert a["epe"] == b["epe"] and b["method"] == "finetune" and b["seed"] == 3
    assert yaml.safe_load((again / "config.yaml").read_text())["settings"] == yaml.safe_load(config.read_text())["settings"]
    edited = tmp_path / "edited.yaml"
    data = yaml.safe_load(config.read_text())
    data["settings"]["train"]["steps"] = 2
    edited.write_text(yaml.safe_dump(data))
    assert main(["run", "--config", str(edited), "--steps", "1", "--out", str(tmp_path / "flag")]) == 0
    assert yaml.safe_load((tmp_path / "flag" / "config.yaml").read_text())["settings"]["train"]["steps"] == 1
    data["settings"]["train"]["stepz"] = 2
    edited.write_text(yaml.safe_dump(data))
    assert main(["run", "--config", str(edited), "--out", str(tmp_path / "bad")]) == 2
    assert "settings.train.stepz" in capsys.readouterr().err


@pytest.mark.slow
def test_tensorboard_mirror_holds_losses_validation_matrix_and_search_probabilities(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "run"
    assert main(["run", "--preset", "smoke", "--out", str(out), "--device", "cpu", "--tensorboard"]) == 0
    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train cloudy/loss", "search cloudy/loss", "growth foggy/loss", "matrix/epe_on_scene0"} <= tags
    assert "search foggy/feature edge 0-1 p(conv)" in tags and "growth sunny/matching_head p(new unit)" in tags
    logged = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    want = [r["loss"] for r in logged if r["event"] == "step" and r["phase"] == "train cloudy"]
    assert [e.value for e in events.Scalars("train cloudy/loss")] == pytest.approx(want) and len(want) == 4
    matrix = json.loads((out / "results.json").read_text())["epe"]
    assert [e.value for e in events.Scalars("matrix/epe_on_scene0")] == pytest.approx([row[0] for row in matrix])


def test_a_failed_block_leaves_no_folder_it_created_and_keeps_everything_else(tmp_path):
    new = tmp_path / "new" / "run"
    with pytest.raises(ValueError):
        with folder_lock(new):
            raise ValueError("bad input")
    assert not new.exists()
    kept = tmp_path / "kept"
    with pytest.raises(ValueError):
        with folder_lock(kept):
            (kept / "results.json").write_text("{}")
            raise ValueError("failed later")
    assert (kept / "results.json").is_file()
    existing = tmp_path / "existing"
    existing.mkdir()
    with pytest.raises(ValueError):
        with folder_lock(existing):
            raise ValueError("bad input")
    assert existing.is_dir()


def test_a_finished_run_carried_as_its_results_and_config_alone_is_reused_as_it_was_run(tmp_path, smoke_rag_run, capsys):
    from ragstereo.continual import runner

    copy = tmp_path / "carried"
    copy.mkdir()
    for name in ("results.json", "config.yaml"):  # what a study or comparison keeps of a run across checkouts
        (copy / name).write_bytes((smoke_rag_run / name).read_bytes())
    capsys.readouterr()
    assert main(["run", "--preset", "smoke", "--out", str(copy), "--device", "cpu"]) == 0
    printed = capsys.readouterr().out
    assert f"rag: reusing {copy / 'results.json'}" in printed
    assert not (copy / "model").exists()  # nothing was learned again
    assert (copy / "results.json").read_bytes() == (smoke_rag_run / "results.json").read_bytes()
    fae = json.loads((copy / "results.json").read_text())["fae"]["epe"]
    assert f"{fae:.3f}" in printed and (copy / "report.md").is_file()  # its figures, and the report written
    assert main(["run", "--preset", "smoke", "--steps", "7", "--out", str(copy), "--device", "cpu"]) == 2
    assert "finished run with other settings" in capsys.readouterr().err
    results = json.loads((copy / "results.json").read_text())
    assert results["environment"]["numerics"] == runner.NUMERICS  # and one of code that computes otherwise is refused
    results["environment"]["numerics"] = runner.NUMERICS - 1
    (copy / "results.json").write_text(json.dumps(results))
    assert main(["run", "--preset", "smoke", "--out", str(copy), "--device", "cpu"]) == 2
    assert f"numerics version {runner.NUMERICS - 1}, this one {runner.NUMERICS}" in capsys.readouterr().err
