"""The task object: what every layer asks instead of comparing task names."""

import pytest
import torch

from ragstereo.nn.network import NetConfig
from ragstereo.tasks.metrics import DepthMeter, StereoMeter
from ragstereo.tasks.task import DEPTH, DETECTION, STEREO, TASKS, task_of


def test_each_task_says_what_it_reads_answers_and_measures():
    assert (STEREO.views, STEREO.output, STEREO.unit, STEREO.photometric) == (2, "disparity", "px", True)
    assert (DEPTH.views, DEPTH.output, DEPTH.unit, DEPTH.photometric) == (1, "depth", "m", False)
    assert STEREO.metric == {"epe": "EPE (px)", "d1": "D1 (share of pixels)"}
    assert DEPTH.metric["epe"] == "RMSE (m)" and isinstance(DEPTH.meter(), DepthMeter)
    assert isinstance(STEREO.meter(), StereoMeter)
    assert (DETECTION.views, DETECTION.output, DETECTION.photometric) == (2, "boxes", False)
    assert DETECTION.metric["epe"] == "100 - AP3D loose (AP points)" and "ap3d_moderate" in DETECTION.scores
    assert len(DETECTION.scores) == 12 and "apbev_loose_hard" in DETECTION.scores
    from ragstereo.core.results import AP_NAMES
    from ragstereo.tasks.detection import AP_KINDS

    assert set(AP_NAMES) == {f"ap{kind}" for kind in AP_KINDS}  # every table the metric keeps has a name
    meter = DETECTION.meter(NetConfig(task="detection", classes=("Pedestrian", "Car")))
    assert meter.classes == ("Pedestrian", "Car")  # the first class is scored


def test_the_task_of_a_config_and_of_a_name_and_a_refusal():
    assert task_of(NetConfig(task="depth")) is DEPTH and task_of("stereo") is STEREO and set(TASKS) == {"stereo", "depth", "detection"}
    with pytest.raises(ValueError, match="task must be one of"):
        task_of("detection?")
    with pytest.raises(ValueError, match="task must be one of"):
        NetConfig(task="flow")


def test_ground_truth_is_the_tasks_own_keys():
    batch = {"disparity": torch.ones(1, 2, 2), "valid": torch.ones(1, 2, 2, dtype=torch.bool)}
    target, valid = STEREO.ground_truth(batch)
    assert target is batch["disparity"] and valid is batch["valid"]
    with pytest.raises(ValueError, match="depth maps"):
        DEPTH.ground_truth(batch)
    with pytest.raises(ValueError, match="objects labels.*synthetic-objects"):
        DETECTION.ground_truth(batch)
    boxes = {"objects": [[]], "projection": torch.eye(3, 4)[None]}
    assert DETECTION.ground_truth(boxes) == (boxes["objects"], boxes["projection"])


def test_a_run_names_the_metric_its_matrices_hold(smoke_rag_run):
    import json

    saved = json.loads((smoke_rag_run / "results.json").read_text())
    assert saved["task"] == "stereo" and saved["metric"] == STEREO.metric
