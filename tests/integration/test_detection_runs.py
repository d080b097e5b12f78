"""``run --task detection`` (paper section 7.2) on the smoke preset: the procedural object set in three
folds, the detector grown as the stereo network with a head per scene, KITTI's AP as the report, the
refusals."""

import math

import pytest

from ragstereo.cli import main
from ragstereo.core.results import RunResults
from ragstereo.tasks.task import DETECTION


@pytest.fixture(scope="module")
def detection_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("detection")
    assert main(["compare", "--preset", "smoke", "--task", "detection", "--out", str(out), "--device", "cpu",
                 "--init", "scratch", "--steps", "2"]) == 0  # every method that learns the task
    return out


def test_every_supported_method_learns_boxes_on_the_three_folds_and_the_architecture_methods_forget_nothing(
        detection_runs):
    runs = {m: RunResults.read(detection_runs / m) for m in ("rag", "finetune", "expert-gate", "learn-to-grow", "joint")}
    for method, res in runs.items():
        assert res.task == "detection" and res.benchmark == "synthetic-objects", method
        assert res.scenes == ["kitti-1", "kitti-2", "kitti-3"] and set(res.detection) == set(DETECTION.scores)
        for i, row in enumerate(res.epe):  # the error matrix holds 100 - AP3D at moderate, loose
            if res.bwt is None and i < len(res.epe) - 1:
                continue  # joint training: only the last row is evaluated
            for j in range(i + 1):
                assert row[j] == pytest.approx(100.0 - res.detection["ap3d_loose_moderate"][i][j]), method
                easy = res.detection["ap3d_easy"][i][j]  # NaN where no car of the fold's test images is easy
                assert math.isnan(easy) or 0.0 <= easy <= 100.0
    for method in ("rag", "expert-gate", "learn-to-grow"):  # every old path bit-identical
        assert runs[method].bwt.epe == 0.0 and runs[method].bwt.d1 == 0.0, method
    assert not math.isnan(runs["finetune"].bwt.epe) and runs["joint"].bwt is None
    text = (detection_runs / "comparison.md").read_text()
    assert "AP3D moderate (%)" in text and "AP3D loose moderate (%)" in text and "100-AP3D loose" in text
    assert "EPE" not in text
    assert "AP-BEV hard (%)" in (detection_runs / "rag" / "report.md").read_text()
    assert not (detection_runs / "sgbm.json").exists()  # no classical row for boxes


def test_a_detectors_scenes_each_keep_a_head_of_their_own(detection_runs):
    import torch

    from ragstereo.inference.model import load_model

    model, _ = load_model(detection_runs / "rag" / "model", torch.device("cpu"))
    net = model.net  # the GrowingNet
    head = net.layers.index("detection_head")
    assert len({path[head] for path in net.paths}) == len(net.paths) == 3


def test_methods_without_detection_and_self_supervision_are_refused(tmp_path, capsys):
    assert main(["run", "--preset", "smoke", "--task", "detection", "--method", "ewc", "--out", str(tmp_path / "e"),
                 "--device", "cpu"]) == 2
    assert "detection" in capsys.readouterr().err and not (tmp_path / "e").exists()
    assert main(["run", "--preset", "smoke", "--task", "detection", "--supervision", "self", "--out",
                 str(tmp_path / "s"), "--device", "cpu", "--init", "scratch", "--steps", "1"]) == 2
    assert "no self-supervised mode" in capsys.readouterr().err and not (tmp_path / "s").exists()


def test_a_detector_predicts_kitti_labels_and_pictures_and_needs_the_calibration(detection_runs, tmp_path, capsys):
    import ragstereo
    from ragstereo.data import formats
    from ragstereo.data.benchmarks import load_benchmark
    from ragstereo.data.layouts.kitti_object import read_labels, read_projection

    record = load_benchmark("synthetic-objects", preset="smoke", progress=False)[0].test[0]
    files = ["--left", str(record.left), "--right", str(record.right)]
    assert main(["predict", "--model", str(detection_runs / "rag"), *files, "--out", str(tmp_path / "none")]) == 2
    assert "--calib" in capsys.readouterr().err and not list(tmp_path.iterdir())
    assert main(["predict", "--model", str(detection_runs / "rag"), *files, "--calib", record.meta["calib"],
                 "--out", str(tmp_path / "frame.txt")]) == 0
    assert "box" in capsys.readouterr().out
    boxes = read_labels(tmp_path / "frame.txt")
    assert all(b.score is not None and b.cls in ("Car", "Pedestrian") for b in boxes)
    left = formats.read_image(record.left)
    assert formats.read_image(tmp_path / "frame_boxes.png").shape == left.shape
    assert formats.read_image(tmp_path / "frame_bev.png").shape[2] == 3
    model = ragstereo.load_model(detection_runs / "rag")  # the Python interface answers the same boxes
    again = model.detect(left, formats.read_image(record.right), read_projection(record.meta["calib"]))
    assert [(b.cls, round(b.score, 4)) for b in again] == [(b.cls, round(b.score, 4)) for b in boxes]
    with pytest.raises(ValueError, match="not boxes"):
        ragstereo.load_model("pretrained").detect(left, left, read_projection(record.meta["calib"]))


def test_evaluate_scores_a_detector_on_its_benchmark_with_kittis_ap(detection_runs, capsys):
    assert main(["evaluate", "--model", str(detection_runs / "rag"), "--preset", "smoke"]) == 0
    printed = capsys.readouterr().out
    assert "synthetic-objects test split" in printed and printed.count("AP3D loose") == 3 and printed.count("AP3D") == 6
    assert main(["evaluate", "--model", str(detection_runs / "rag"), "--preset", "smoke", "--scale", "0.5"]) == 2
    assert "own size" in capsys.readouterr().err


@pytest.mark.slow
def test_a_detector_pretrained_on_other_worlds_is_where_every_method_starts(tmp_path, capsys):
    from dataclasses import replace

    import torch
    import yaml

    from ragstereo.continual.presets import get_preset
    from ragstereo.core.checkpoint import load_checkpoint
    from ragstereo.data.benchmarks import load_benchmark, object_pretraining_source
    from ragstereo.inference.pretrained import resolve_initialisation
    from ragstereo.nn.network import StereoNet

    out = tmp_path / "pre"
    assert main(["pretrain", "--task", "detection", "--preset", "smoke", "--steps", "2", "--pairs", "8",
                 "--no-supernet", "--out", str(out), "--device", "cpu"]) == 0
    assert "validation 100 - AP3D loose" in capsys.readouterr().out
    manifest, saved = load_checkpoint(out / "base" / "model")
    assert manifest["model"]["config"]["task"] == "detection" and any(k.startswith("units.detection_head.") for k in saved)
    # its worlds are none of the benchmark's: the render seed is offset from the run's
    frames = {r.left.read_bytes() for r in object_pretraining_source("smoke", 0, 8, progress=False).train}
    benchmark = [r.left.read_bytes() for scene in load_benchmark("synthetic-objects", preset="smoke", progress=False)
                 for r in scene.train + scene.test]
    assert len(frames) == 6 and benchmark and not frames.intersection(benchmark)

    config = replace(get_preset("smoke").net, task="detection")
    init = resolve_initialisation(str(out), config)
    net = init.base_weights(StereoNet(config))  # the head too: a detector's pretraining
    assert all(torch.equal(net.state_dict()[k], v) for k, v in saved.items())
    with pytest.raises(ValueError, match="another network"):
        resolve_initialisation(str(out), get_preset("smoke").net)  # a stereo run cannot start from a detector

    run = tmp_path / "run"
    assert main(["run", "--task", "detection", "--preset", "smoke", "--method", "finetune", "--init", str(out),
                 "--steps", "1", "--out", str(run), "--device", "cpu"]) == 0
    assert yaml.safe_load((run / "config.yaml").read_text())["init"]["folder"] == str(out.resolve())
    with pytest.raises(SystemExit):
        main(["pretrain", "--task", "depth", "--preset", "smoke", "--out", str(tmp_path / "d")])

