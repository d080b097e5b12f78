"""``ragstereo learn``: a user's own scene into a saved continual model, old scenes untouched."""

import json

import pytest
import torch

from ragstereo.cli import main
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.inference.model import load_model


@pytest.fixture(scope="module")
def run_dir(smoke_rag_run):
    return smoke_rag_run


def _frame_list(tmp_path, records, with_disparity: bool):
    lines = [f"{r.left} {r.right}" + (f" {r.disparity}" if with_disparity else "") for r in records]
    path = tmp_path / "frames.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.slow
@pytest.mark.parametrize("supervision", ["self", "gt"])
def test_learn_adds_a_scene_and_leaves_the_old_paths_bit_identical(run_dir, tmp_path, capsys, supervision):
    city = load_benchmark("synthetic-roads", preset="smoke", progress=False)[1]
    frames = _frame_list(tmp_path, city.train + city.test, with_disparity=True)
    out = tmp_path / "grown"
    assert main(["learn", "--model", str(run_dir), "--frames", str(frames), "--scene", "city", "--out", str(out),
                 "--supervision", supervision, "--device", "cpu"]) == 0
    printed = capsys.readouterr().out
    assert "now knows cloudy, foggy, rainy, sunny, city" in printed
    manifest = json.loads((out / "model" / "manifest.json").read_text())
    assert manifest["model"]["scenes"] == ["cloudy", "foggy", "rainy", "sunny", "city"]
    learned = manifest["run"]["learned"][0]
    assert learned["scene"] == "city" and learned["split_seed"] == 0 and learned["supervision"] == {"gt": "supervised"}.get(supervision, supervision)
    assert len(learned["held_out"]) >= 1 and learned["train"] + len(learned["held_out"]) == len(city.train + city.test)
    old, _ = load_model(run_dir / "model")
    new, _ = load_model(out / "model")
    torch.manual_seed(0)
    left, right = torch.rand(2, 3, 48, 96), torch.rand(2, 3, 48, 96)
    with torch.no_grad():
        for k in range(4):  # every old scene's path gives exactly what it gave before
            assert torch.equal(old(left, right, k), new(left, right, k))
    summary = json.loads((out / "learn.json").read_text())
    assert summary["held_out_eval"]["own_path"]["epe"] > 0
    # the routers learned the new scene: its frames go to it (Expert Gate's autoencoders here: at the smoke
    # preset's 30 router steps the scene router still sends most frames to the first scene)
    from ragstereo.data.dataset import load_record

    assert set(new.routers) == {"scene-router", "expert-gate"} and len(new.routers["expert-gate"].autoencoders) == 5
    with torch.no_grad():
        chosen = [int(new.route(load_record(r, with_labels=False)["left"][None], "expert-gate").scene[0])
                  for r in city.train]
    assert sum(c == 4 for c in chosen) / len(chosen) >= 0.5, chosen


def test_learn_refuses_what_it_cannot_do(run_dir, tmp_path, capsys):
    city = load_benchmark("synthetic-roads", preset="smoke", progress=False)[1]
    unlabelled = _frame_list(tmp_path, city.train, with_disparity=False)
    common = ["--model", str(run_dir), "--frames", str(unlabelled), "--device", "cpu"]
    assert main(["learn", *common, "--scene", "foggy", "--out", str(tmp_path / "a")]) == 2
    assert "knows a scene 'foggy' already" in capsys.readouterr().err
    assert main(["learn", *common, "--scene", "city", "--supervision", "gt", "--out", str(tmp_path / "b")]) == 2
    assert "needs a disparity for every frame" in capsys.readouterr().err
    assert not (tmp_path / "b" / "model").exists()
