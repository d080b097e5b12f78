"""train -> predict through the CLI on the smoke preset."""

import json

import numpy as np
import pytest
import torch
from PIL import Image

from ragstereo.cli import main
from ragstereo.data import formats
from ragstereo.inference.model import load_model


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["train", "--preset", "smoke", "--out", str(out), "--steps", "3", "--device", "cpu"]) == 0
    return out


def test_train_writes_a_run_folder(trained):
    for name in ("config.yaml", "metrics.jsonl", "results.json", "model/manifest.json"):
        assert (trained / name).is_file(), name


def test_a_failed_overwrite_leaves_the_previous_run_as_it_was(trained, tmp_path, monkeypatch, capsys):
    import shutil

    import ragstereo.train.trainer

    out = tmp_path / "copy"
    shutil.copytree(trained, out)
    files = lambda: {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"}
    before = files()

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device", str(out / "metrics.jsonl"))

    monkeypatch.setattr(ragstereo.train.trainer, "fit", full_disk)
    assert main(["train", "--preset", "smoke", "--out", str(out), "--steps", "2", "--overwrite"]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert files() == before  # no partial config or metrics either
    lines = [json.loads(l) for l in (trained / "metrics.jsonl").read_text().splitlines()]
    assert [l["step"] for l in lines if l["event"] == "step"] == [0, 1, 2]
    assert any(l["event"] == "val" for l in lines)
    result = json.loads((trained / "results.json").read_text())
    assert result["test"]["images"] == 4 and np.isfinite(result["test"]["epe"])


def test_train_refuses_to_overwrite_a_model(trained, capsys):
    assert main(["train", "--preset", "smoke", "--out", str(trained), "--steps", "1"]) == 2
    assert "--overwrite" in capsys.readouterr().err


def _pair(tmp_path, h, w):
    rng = np.random.default_rng(0)
    img = rng.random((h, w, 3))
    formats.write_image(tmp_path / "l.png", img)
    formats.write_image(tmp_path / "r.png", np.roll(img, -2, axis=1))
    return tmp_path / "l.png", tmp_path / "r.png"


def test_predict_any_size_png_reads_back_within_quantisation(trained, tmp_path, capsys):
    left, right = _pair(tmp_path, 41, 67)
    out = tmp_path / "disp.png"
    assert main(["predict", "--model", str(trained), "--left", str(left), "--right", str(right),
                 "--out", str(out), "--no-polish"]) == 0
    assert "polished" not in capsys.readouterr().out
    disp, _ = formats.read_kitti_disparity(out)
    assert disp.shape == (41, 67)
    assert Image.open(tmp_path / "disp_color.png").mode == "RGB"
    model, _ = load_model(trained / "model")
    to_t = lambda p: torch.from_numpy(formats.read_image(p).transpose(2, 0, 1).copy())[None]
    with torch.no_grad():
        direct = model(to_t(left), to_t(right))[0].numpy()
    assert np.abs(disp - direct).max() <= 1 / 256
    # by default the answer is the network's polished at the pair's size, and says so
    assert main(["predict", "--model", str(trained), "--left", str(left), "--right", str(right),
                 "--out", str(tmp_path / "polished.npy")]) == 0
    assert "; polished (SGBM's answer competing, local census matching" in capsys.readouterr().out
    from ragstereo.inference.polish import polish

    polished, _ = formats.read_npy_disparity(tmp_path / "polished.npy")
    want = polish(formats.read_image(left), formats.read_image(right), direct)
    assert np.abs(polished - np.clip(want, 0, None)).max() < 1e-3


@pytest.mark.parametrize("fmt", ["pfm", "npy"])
def test_predict_other_formats(trained, tmp_path, fmt):
    left, right = _pair(tmp_path, 24, 40)
    assert main(["predict", "--model", str(trained / "model"), "--left", str(left), "--right", str(right),
                 "--out", str(tmp_path / "d"), "--format", fmt]) == 0
    disp, _ = formats.read_disparity(tmp_path / f"d.{fmt}", fmt)
    assert disp.shape == (24, 40)


def test_predict_bad_inputs(trained, tmp_path, capsys):
    left, _ = _pair(tmp_path, 24, 40)
    formats.write_image(tmp_path / "small.png", np.zeros((20, 40, 3)))
    assert main(["predict", "--model", str(trained), "--left", str(left), "--right", str(tmp_path / "small.png"),
                 "--out", str(tmp_path / "x.png")]) == 2
    assert "differ in size" in capsys.readouterr().err
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n")
    assert main(["predict", "--model", str(trained), "--left", str(left), "--right", str(tmp_path / "broken.png"),
                 "--out", str(tmp_path / "x.png")]) == 2
    assert "broken.png" in capsys.readouterr().err
    assert main(["predict", "--model", str(tmp_path), "--left", str(left), "--right", str(left),
                 "--out", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()
    before = left.read_bytes()
    assert main(["predict", "--model", str(trained), "--left", str(left), "--right", str(left),
                 "--out", str(left)]) == 2
    assert "would overwrite an input image" in capsys.readouterr().err and left.read_bytes() == before


def test_sgbm_command(capsys):
    assert main(["sgbm", "--preset", "smoke", "--scene", "sunny"]) == 0
    assert "SGBM on synthetic-weather/sunny test: EPE" in capsys.readouterr().out


def test_evaluate_command_covers_every_scene(trained, capsys):
    assert main(["evaluate", "--model", str(trained), "--preset", "smoke", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "trained on cloudy" in out
    for scene in ("cloudy", "foggy", "rainy", "sunny"):
        assert f"\n{scene}" in out or out.startswith(scene)


def test_predict_with_a_camera_writes_depth_and_a_point_cloud(trained, tmp_path, capsys):
    from ragstereo.inference.geometry import read_ply

    left, right = _pair(tmp_path, 24, 40)
    out = tmp_path / "d.npy"
    assert main(["predict", "--model", str(trained), "--left", str(left), "--right", str(right), "--out", str(out),
                 "--focal", "100", "--baseline", "0.5", "--edge-threshold", "1e9"]) == 0
    disp, valid = formats.read_npy_disparity(out)
    depth = np.load(tmp_path / "d_depth.npy")
    assert np.allclose(depth[valid], 50.0 / disp[valid], rtol=1e-5)
    points, colours = read_ply(tmp_path / "d.ply")
    assert len(points) == valid.sum() and np.allclose(np.sort(points[:, 2]), np.sort(depth[valid]), rtol=1e-5)
    assert "points in" in capsys.readouterr().out
    assert main(["predict", "--model", str(trained), "--left", str(left), "--right", str(right), "--out", str(out),
                 "--focal", "100"]) == 2
    assert "go together" in capsys.readouterr().err


@pytest.mark.slow
def test_export_gives_an_onnx_graph_that_agrees_with_pytorch(trained, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    out = tmp_path / "onnx"
    assert main(["export", "--model", str(trained), "--out", str(out), "--size", "48x96"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["paths"] == {"model": "path-model.onnx"} and manifest["stride"] == 12
    printed = capsys.readouterr().out
    diff = float(printed.split("largest disparity difference ")[1].split(" px")[0])
    assert diff < 1e-3, printed
    assert main(["export", "--model", str(trained), "--out", str(out), "--size", "50x96"]) == 2
    assert "multiple of the stride" in capsys.readouterr().err
    from ragstereo.core.locks import folder_lock

    with folder_lock(out, "export folder"):  # another writer in the folder: refused before anything is written
        assert main(["export", "--model", str(trained), "--out", str(out), "--size", "48x96"]) == 2
    assert "in use by process" in capsys.readouterr().err


def test_predict_refuses_a_pair_too_large_for_the_memory_or_the_limit(trained, tmp_path, monkeypatch, capsys):
    from ragstereo.inference import tiling

    left, right = _pair(tmp_path, 24, 40)
    args = ["predict", "--model", str(trained), "--left", str(left), "--right", str(right), "--out", str(tmp_path / "d.png")]
    assert main(args + ["--max-pixels", "500"]) == 2
    assert "more than --max-pixels 500" in capsys.readouterr().err
    monkeypatch.setattr(tiling, "available_memory", lambda: 1000)
    assert main(args) == 2
    assert "needs about" in capsys.readouterr().err and not (tmp_path / "d.png").exists()


def test_predict_runs_a_pair_in_strips_when_the_whole_does_not_fit(trained, tmp_path, monkeypatch, capsys):
    from ragstereo.inference import model as models
    from ragstereo.nn.network import inference_bytes

    left, right = _pair(tmp_path, 400, 40)
    args = ["predict", "--model", str(trained), "--left", str(left), "--right", str(right), "--no-polish"]
    assert main(args + ["--out", str(tmp_path / "whole.npy")]) == 0
    config = models.load_model(trained / "model")[0].config
    from ragstereo.inference import tiling

    monkeypatch.setattr(tiling, "available_memory", lambda: inference_bytes(config, 400, 40) - 1)
    assert main(args + ["--out", str(tmp_path / "strips.npy")]) == 0
    assert " strips of " in capsys.readouterr().out
    whole, _ = formats.read_npy_disparity(tmp_path / "whole.npy")
    strips, _ = formats.read_npy_disparity(tmp_path / "strips.npy")
    assert np.abs(whole - strips).max() < 0.01
    assert main(args + ["--out", str(tmp_path / "forced.npy"), "--strip-rows", "50"]) == 0
    assert "in 8 strips of 50 rows" in capsys.readouterr().out


def test_predict_at_half_scale_answers_at_the_input_size(trained, tmp_path, capsys):
    left, right = _pair(tmp_path, 48, 72)
    args = ["predict", "--model", str(trained), "--left", str(left), "--right", str(right)]
    assert main(args + ["--out", str(tmp_path / "half.npy"), "--scale", "0.5"]) == 0
    assert "run at 36x24 (scale 0.5)" in capsys.readouterr().out
    half, _ = formats.read_npy_disparity(tmp_path / "half.npy")
    assert half.shape == (48, 72) and np.isfinite(half).all()
    with pytest.raises(SystemExit) as refused:
        main(args + ["--out", str(tmp_path / "x.npy"), "--scale", "0"])
    assert refused.value.code == 2
    assert "--scale: at least 0.0625 expected" in capsys.readouterr().err and not (tmp_path / "x.npy").exists()


def test_evaluate_at_a_scale_names_it(trained, capsys):
    assert main(["evaluate", "--model", str(trained), "--preset", "smoke", "--device", "cpu", "--scale", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "run at scale 0.5" in out and "EPE" in out
    assert main(["evaluate", "--model", str(trained), "--preset", "smoke", "--device", "cpu", "--polish",
                 "--limit", "1"]) == 0
    assert "each answer polished, the first 1 pairs of each scene" in capsys.readouterr().out


def test_predict_and_evaluate_refine_on_each_pair_and_leave_the_model_as_saved(trained, tmp_path, capsys):
    left, right = _pair(tmp_path, 24, 40)
    weights = {p.name: p.read_bytes() for p in (trained / "model").iterdir() if p.is_file()}
    args = ["predict", "--model", str(trained), "--left", str(left), "--right", str(right)]
    assert main(args + ["--out", str(tmp_path / "plain.npy")]) == 0
    assert main(args + ["--out", str(tmp_path / "refined.npy"), "--refine", "2"]) == 0
    assert "refined on the pair for 2 steps (lr 0.001) towards its polished answer" in capsys.readouterr().out
    plain, _ = formats.read_npy_disparity(tmp_path / "plain.npy")
    refined, _ = formats.read_npy_disparity(tmp_path / "refined.npy")
    assert refined.shape == plain.shape and not np.array_equal(refined, plain)
    assert {p.name: p.read_bytes() for p in (trained / "model").iterdir() if p.is_file()} == weights
    assert main(args + ["--out", str(tmp_path / "strips.npy"), "--refine", "2", "--strip-rows", "12"]) == 2
    assert "--refine adapts on the whole pair" in capsys.readouterr().err and not (tmp_path / "strips.npy").exists()
    with pytest.raises(SystemExit) as refused:
        main(args + ["--out", str(tmp_path / "x.npy"), "--refine", "-1"])
    assert refused.value.code == 2 and not (tmp_path / "x.npy").exists()
    assert main(["evaluate", "--model", str(trained), "--preset", "smoke", "--device", "cpu", "--refine", "1",
                 "--limit", "1"]) == 0
    out = capsys.readouterr().out
    assert "refined on each pair for 1 steps (lr 0.001), the first 1 pairs of each scene" in out
    assert out.count("(1 pairs)") == 4
    assert main(["evaluate", "--model", str(trained), "--preset", "smoke", "--device", "cpu", "--refine", "1",
                 "--polish", "--auto-scale", "--limit", "1"]) == 0  # pair by pair as predict refines
    out = capsys.readouterr().out
    assert "scale chosen per pair" in out and "each answer polished" in out and out.count("(1 pairs)") == 4
