"""``run --task depth`` (paper section 7.1) on the smoke preset: every supported method, zero
forgetting for the architecture methods, the results contract, the refusals."""

import json

import pytest
import torch

from ragstereo.cli import main
from ragstereo.tasks.metrics import DepthMeter
from ragstereo.inference.model import load_model
from ragstereo.core.results import RunResults


@pytest.fixture(scope="module")
def depth_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("depth")
    assert main(["compare", "--preset", "smoke", "--task", "depth", "--out", str(out), "--device", "cpu",
                 "--init", "scratch"]) == 0
    return out


@pytest.mark.slow
def test_every_supported_method_learns_depth_and_the_architecture_methods_forget_nothing(depth_runs):
    runs = {m: RunResults.read(depth_runs / m) for m in ("rag", "finetune", "expert-gate", "learn-to-grow", "joint")}
    for method, res in runs.items():
        assert res.task == "depth" and set(res.depth) == set(DepthMeter.KEYS), method
        assert res.epe == res.depth["rmse"], method  # the error matrix holds RMSE
        last = res.depth["delta1"][-1]
        assert all(abs(d - (1 - x)) < 1e-9 for d, x in zip(res.d1[-1], last)), method
    for method in ("rag", "expert-gate", "learn-to-grow"):
        assert runs[method].bwt.epe == 0.0 and runs[method].bwt.d1 == 0.0, method  # old paths bit-identical
    assert runs["joint"].bwt is None
    text = (depth_runs / "comparison.md").read_text()
    assert "RMSE (m)" in text and "δ < 1.25 (%)" in text and "EPE" not in text
    assert "RMSE" in (depth_runs / "rag" / "report.md").read_text()
    assert not (depth_runs / "sgbm.json").exists()  # a stereo matcher has no depth row


def test_a_depth_model_predicts_from_the_left_view_and_evaluates_in_metres(depth_runs, tmp_path, capsys):
    from ragstereo.data.benchmarks import load_benchmark
    from ragstereo.data import formats

    model, manifest = load_model(depth_runs / "rag" / "model", torch.device("cpu"))
    assert model.config.task == "depth" and manifest["model"]["config"]["task"] == "depth"
    record = load_benchmark("synthetic-weather", preset="smoke", progress=False)[0].test[0]
    assert main(["predict", "--model", str(depth_runs / "rag"), "--left", str(record.left),
                 "--out", str(tmp_path / "d.png")]) == 0
    depth, valid = formats.read_disparity(tmp_path / "d.png", "kitti")
    assert valid.all() and 0 < depth.min() and depth.max() < model.config.max_depth
    assert "m," in capsys.readouterr().out and (tmp_path / "d_color.png").is_file()
    assert main(["predict", "--model", str(depth_runs / "rag"), "--left", str(record.left),
                 "--out", str(tmp_path / "r.png"), "--refine", "2"]) == 2
    assert "a depth model reads the left view only" in capsys.readouterr().err and not (tmp_path / "r.png").exists()
    assert main(["evaluate", "--model", str(depth_runs / "rag"), "--preset", "smoke"]) == 0
    printed = capsys.readouterr().out
    last = RunResults.read(depth_runs / "rag").depth["rmse"][-1]
    assert f"RMSE {last[0]:7.3f} m" in printed  # each scene's own path, as the run evaluated it


def test_methods_without_depth_and_mixed_tasks_are_refused(depth_runs, tmp_path, capsys):
    for method in ("ewc", "icarl", "moe"):
        assert main(["run", "--preset", "smoke", "--task", "depth", "--method", method,
                     "--out", str(tmp_path / method), "--device", "cpu"]) == 2
        assert "depth" in capsys.readouterr().err
    assert main(["run", "--preset", "smoke", "--task", "depth", "--supervision", "self",
                 "--out", str(tmp_path / "self"), "--device", "cpu"]) == 2
    assert "self-supervised" in capsys.readouterr().err
    # a stereo comparison cannot reuse the depth runs' folder
    assert main(["compare", "--preset", "smoke", "--methods", "finetune", "--out", str(depth_runs),
                 "--device", "cpu"]) == 2
    assert "other settings" in capsys.readouterr().err
    # stream and learn are for stereo models: refused before anything is written
    frames = tmp_path / "frames"
    (frames / "left").mkdir(parents=True)
    (frames / "right").mkdir()
    from ragstereo.data.benchmarks import load_benchmark

    record = load_benchmark("synthetic-weather", preset="smoke", progress=False)[0].test[0]
    for side in ("left", "right"):
        (frames / side / "000000.png").write_bytes(getattr(record, side).read_bytes())
    assert main(["stream", "--model", str(depth_runs / "rag"), "--frames", str(frames),
                 "--out", str(tmp_path / "s")]) == 2
    assert "depth model" in capsys.readouterr().err and not (tmp_path / "s").exists()
    assert main(["learn", "--model", str(depth_runs / "rag"), "--frames", str(frames), "--scene", "night",
                 "--out", str(tmp_path / "l")]) == 2
    assert "depth model" in capsys.readouterr().err and not (tmp_path / "l").exists()
    config = json.loads((depth_runs / "rag" / "model" / "manifest.json").read_text())["run"]
    assert len(config["scores"]) == 4 and set(config["scores"][-1][0]) >= set(DepthMeter.KEYS)


@pytest.mark.slow
def test_a_depth_path_exports_to_onnx_named_and_checked_as_depth(depth_runs, tmp_path, capsys):
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    assert main(["export", "--model", str(depth_runs / "rag"), "--out", str(tmp_path / "onnx"), "--scene", "cloudy",
                 "--size", "48x96"]) == 0
    assert "largest depth difference" in capsys.readouterr().out
    graph = onnx.load(str(tmp_path / "onnx" / "path-cloudy.onnx")).graph
    assert [o.name for o in graph.output] == ["depth"]
    assert "metres" in json.loads((tmp_path / "onnx" / "manifest.json").read_text())["output"]
