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
    assert main(["compare", "--preset", "smoke", "--task", "detection", "--methods", "rag,finetune", "--out", str(out),
                 "--device", "cpu", "--init", "scratch", "--steps", "2"]) == 0
    return out


def test_rag_and_finetune_learn_boxes_on_the_three_folds_and_rag_forgets_nothing(detection_runs):
    runs = {m: RunResults.read(detection_runs / m) for m in ("rag", "finetune")}
    for method, res in runs.items():
        assert res.task == "detection" and res.benchmark == "synthetic-objects", method
        assert res.scenes == ["kitti-1", "kitti-2", "kitti-3"] and set(res.detection) == set(DETECTION.scores)
        for i, row in enumerate(res.epe):  # the error matrix holds 100 - AP3D at moderate
            for j in range(i + 1):
                assert row[j] == pytest.approx(100.0 - res.detection["ap3d_moderate"][i][j]), method
                easy = res.detection["ap3d_easy"][i][j]  # NaN where no car of the fold's test images is easy
                assert math.isnan(easy) or 0.0 <= easy <= 100.0
    assert runs["rag"].bwt.epe == 0.0 and runs["rag"].bwt.d1 == 0.0  # every old path bit-identical
    assert not math.isnan(runs["finetune"].bwt.epe)
    text = (detection_runs / "comparison.md").read_text()
    assert "AP3D moderate (%)" in text and "100-AP3D" in text and "EPE" not in text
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
