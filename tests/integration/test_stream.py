"""The scene-switching synthetic stream and `ragstereo stream` over it."""

import csv
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch

from ragstereo.cli import main
from ragstereo.continual.runner import run_stream
from ragstereo.continual.strategies import RAG, StrategyContext
from ragstereo.data import formats
from ragstereo.data.benchmarks import BENCHMARKS, load_benchmark
from ragstereo.data.synthetic import stream_schedule
from ragstereo.continual.presets import get_preset

SMOKE = get_preset("smoke")


def test_schedule_switches_scene_every_segment():
    specs = BENCHMARKS["synthetic-weather"].synthetic
    scenes = stream_schedule(specs, 23, 4, seed=0)
    assert len(scenes) == 23
    segments = [scenes[i:i + 4] for i in range(0, 23, 4)]
    assert all(len(set(seg)) == 1 for seg in segments)
    assert all(a[0] != b[0] for a, b in zip(segments, segments[1:]))
    assert stream_schedule(specs, 23, 4, seed=0) == scenes
    with pytest.raises(ValueError):
        stream_schedule(specs, 0, 4, seed=0)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic") / "weather"
    assert main(["make-synthetic", "--out", str(out), "--preset", "smoke", "--stream-frames", "6",
                 "--switch-every", "2"]) == 0
    return out


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    stream = load_benchmark("synthetic-weather", preset="smoke", progress=False)
    preset = replace(SMOKE, search=replace(SMOKE.search, epochs=0))
    run = tmp_path_factory.mktemp("run")
    run_stream(RAG(StrategyContext(preset, torch.device("cpu"), progress=False)), stream[:2], run,
               "synthetic-weather", "smoke", progress=False)
    return run


@pytest.mark.slow
def test_make_synthetic_writes_the_switching_stream(synthetic):
    lines = (synthetic / "stream" / "frames.txt").read_text().splitlines()
    assert len(lines) == 6
    cols = [line.split() for line in lines]
    assert all(len(c) == 4 and (synthetic / "stream" / c[0]).is_file() and (synthetic / "stream" / c[2]).is_file()
               for c in cols)
    assert cols[0][3] == cols[1][3] != cols[2][3] == cols[3][3]
    before = (synthetic / "stream" / "stream.json").stat().st_mtime_ns
    assert main(["make-synthetic", "--out", str(synthetic), "--preset", "smoke", "--stream-frames", "6",
                 "--switch-every", "2"]) == 0
    assert (synthetic / "stream" / "stream.json").stat().st_mtime_ns == before  # kept, not rendered again


@pytest.mark.slow
def test_stream_routes_every_frame_and_writes_outputs(synthetic, model, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["stream", "--model", str(model), "--frames", str(synthetic / "stream"), "--out", str(out),
                 "--window", "3", "--format", "npy"]) == 0
    printed = capsys.readouterr().out
    assert "routing overhead" in printed and "routing accuracy" in printed
    rows = list(csv.DictReader(open(out / "frames.csv")))
    assert [r["frame"] for r in rows] == [f"{k:06d}" for k in range(6)]
    assert {"error_cloudy", "error_foggy", "z_cloudy", "unknown", "routed", "scene", "route_ms", "stereo_ms",
            "epe", "d1", "true_scene"} <= set(rows[0])
    assert len(list((out / "disparity").glob("*.npy"))) == 6 and len(list((out / "color").glob("*.png"))) == 6
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 6 and sum(summary["chosen"].values()) == 6 and summary["window"] == 3
    # the smoothed decision is the majority of the last three raw decisions
    from ragstereo.router.router import majority
    raw = [["cloudy", "foggy"].index(r["routed"]) for r in rows]
    assert [r["scene"] for r in rows] == [["cloudy", "foggy"][majority(raw[:i + 1], 3)] for i in range(6)]
    # the disparity of a frame is the chosen path's prediction
    from ragstereo.inference.model import load_model
    net, _ = load_model(model / "model")
    first = (synthetic / "stream" / "frames.txt").read_text().split()
    to_t = lambda p: torch.from_numpy(formats.read_image(synthetic / "stream" / p).transpose(2, 0, 1).copy())[None]
    with torch.no_grad():
        want = net(to_t(first[0]), to_t(first[1]), ["cloudy", "foggy"].index(rows[0]["scene"]))[0].clamp_min(0)
    got, _ = formats.read_npy_disparity(out / "disparity" / "000000.npy")
    assert np.abs(got - want.numpy()).max() < 1e-5


def test_stream_with_a_forced_scene_and_a_plain_folder(synthetic, model, tmp_path):
    folder = tmp_path / "frames"
    for side in ("left", "right"):
        shutil.copytree(synthetic / "stream" / side, folder / side)
    out = tmp_path / "out"
    assert main(["stream", "--model", str(model), "--frames", str(folder), "--out", str(out), "--scene", "foggy"]) == 0
    rows = list(csv.DictReader(open(out / "frames.csv")))
    assert len(rows) == 6 and {r["scene"] for r in rows} == {"foggy"} and "epe" not in rows[0]
    assert float(rows[0]["route_ms"]) == 0.0
    plain = tmp_path / "plain"
    assert main(["stream", "--model", str(model), "--frames", str(folder), "--out", str(plain),
                 "--router", "expert-gate"]) == 0
    assert len(list(csv.DictReader(open(plain / "frames.csv")))) == 6
    assert main(["stream", "--model", str(model), "--frames", str(folder), "--out", str(tmp_path / "x"),
                 "--router", "nope"]) == 2


def test_stream_oracle_runs_the_labelled_scene_path(synthetic, model, tmp_path, capsys):
    lines = (synthetic / "stream" / "frames.txt").read_text().splitlines()
    mine = tmp_path / "frames.txt"
    mine.write_text("".join(" ".join(str(synthetic / "stream" / c) for c in line.split()[:3]) + " foggy\n"
                            for line in lines[:3]))
    out = tmp_path / "oracle"
    assert main(["stream", "--model", str(model), "--frames", str(mine), "--out", str(out), "--oracle"]) == 0
    assert "oracle paths" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "frames.csv")))
    assert {r["scene"] for r in rows} == {"foggy"} and all(r["true_scene"] == "foggy" for r in rows)
    assert main(["stream", "--model", str(model), "--frames", str(synthetic / "stream"), "--out",
                 str(tmp_path / "bad"), "--oracle"]) == 2  # the stream has scenes this model never learned
    assert "oracle path needs" in capsys.readouterr().err


def test_stream_bad_input_exits_2_and_writes_nothing(synthetic, model, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["stream", "--model", str(model), "--frames", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "no such folder" in capsys.readouterr().err and not out.exists()
    bad = tmp_path / "list.txt"
    bad.write_text("left/000000.png\n")
    assert main(["stream", "--model", str(model), "--frames", str(bad), "--out", str(out)]) == 2
    assert "expected 'left right" in capsys.readouterr().err and not out.exists()
    missing = synthetic / "stream" / "missing.txt"
    missing.write_text("left/000000.png right/999999.png\n")
    try:
        assert main(["stream", "--model", str(model), "--frames", str(missing), "--out", str(out)]) == 2
        assert "does not exist" in capsys.readouterr().err and not out.exists()
    finally:
        missing.unlink()
    out.mkdir()
    (out / "x").write_text("")
    assert main(["stream", "--model", str(model), "--frames", str(synthetic / "stream"), "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err


def test_an_interrupted_stream_keeps_its_frames_and_the_same_command_continues(synthetic, model, tmp_path, capsys):
    frames_dir = tmp_path / "frames"
    shutil.copytree(synthetic / "stream", frames_dir)
    lines = (frames_dir / "frames.txt").read_text().splitlines()
    broken = frames_dir / lines[4].split()[0]  # the left image of the fifth frame
    good = broken.read_bytes()
    broken.write_bytes(b"\x89PNG\r\n")
    out = tmp_path / "out"
    command = ["stream", "--model", str(model), "--frames", str(frames_dir), "--out", str(out), "--format", "npy"]
    assert main(command) == 2
    assert len(list((out / "disparity").iterdir())) == 4 and not (out / "summary.json").exists()
    assert main(command + ["--window", "5"]) == 2  # other settings do not continue it
    assert "other window" in capsys.readouterr().err
    broken.write_bytes(good)
    assert main(command) == 0
    resumed = (out / "frames.csv").read_text()
    assert main(command[:-4] + ["--out", str(tmp_path / "whole"), "--format", "npy"]) == 0
    strip = lambda text: [row.split(",")[:2] for row in text.splitlines()]  # frame and left, not latencies
    assert strip(resumed) == strip((tmp_path / "whole" / "frames.csv").read_text())
    for f in (tmp_path / "whole" / "disparity").iterdir():
        assert np.array_equal(np.load(f), np.load(out / "disparity" / f.name))


def test_skip_bad_records_the_frame_and_goes_on(synthetic, model, tmp_path, capsys):
    frames_dir = tmp_path / "frames"
    shutil.copytree(synthetic / "stream", frames_dir)
    lines = (frames_dir / "frames.txt").read_text().splitlines()
    (frames_dir / lines[4].split()[0]).write_bytes(b"garbage")
    out = tmp_path / "out"
    assert main(["stream", "--model", str(model), "--frames", str(frames_dir), "--out", str(out), "--skip-bad"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [s["frame"] for s in summary["skipped"]] == ["000004"] and "skipped 000004" in capsys.readouterr().out
    assert summary["frames"] == len(list((out / "disparity").iterdir()))


def test_stream_with_a_camera_writes_depth_and_points_per_frame(synthetic, model, tmp_path):
    from ragstereo.inference.geometry import read_ply

    out = tmp_path / "out"
    assert main(["stream", "--model", str(model), "--frames", str(synthetic / "stream"), "--out", str(out),
                 "--format", "npy", "--focal", "80", "--baseline", "0.5"]) == 0
    disparity = sorted((out / "disparity").iterdir())
    assert [p.stem for p in disparity] == sorted(p.stem for p in (out / "depth").iterdir())
    d, valid = formats.read_npy_disparity(disparity[0])
    depth = np.load(out / "depth" / disparity[0].name)
    assert np.allclose(depth[valid], 40.0 / d[valid], rtol=1e-5)
    points, _ = read_ply(out / "points" / f"{disparity[0].stem}.ply")
    row = next(csv.DictReader(open(out / "frames.csv")))
    assert int(row["points"]) == len(points) and int(row["points"]) + int(row["flying_pixels"]) <= valid.sum()
    from PIL import Image

    error = Image.open(out / "error" / f"{disparity[0].stem}.png")  # the frames carry ground truth
    assert error.mode == "RGB" and error.size == Image.open(out / "color" / f"{disparity[0].stem}.png").size


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["mad", "full"])
def test_stream_adapts_online_without_touching_the_saved_model(synthetic, model, tmp_path, capsys, mode):
    import hashlib

    weights = lambda folder: {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                              for p in (folder / "model").glob("*.safetensors")}
    before = weights(model)
    out, saved = tmp_path / "out", tmp_path / "adapted"
    assert main(["stream", "--model", str(model), "--frames", str(synthetic / "stream"), "--out", str(out),
                 "--adapt", mode, "--adapt-lr", "1e-3", "--save", str(saved)]) == 0
    assert "adapted online" in capsys.readouterr().out
    assert weights(model) == before  # the saved model is never changed
    with open(out / "frames.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and all(float(r["adapt_loss"]) > 0 for r in rows)
    blocks = {r["adapted"] for r in rows}
    assert blocks == {"0+1+2+3+4"} if mode == "full" else all(b in {"0", "1", "2", "3", "4"} for b in blocks)
    from ragstereo.inference.model import load_model

    original, _ = load_model(model / "model")
    adapted, manifest = load_model(saved)
    assert manifest["adapted"]["mode"] == mode and manifest["adapted"]["steps"] == 6
    changed = [k for k, v in adapted.net.state_dict().items() if not torch.equal(v, original.net.state_dict()[k])]
    assert changed and all(".running_" not in k and "num_batches" not in k for k in changed)  # BN statistics kept
    assert main(["stream", "--model", str(model), "--frames", str(synthetic / "stream"), "--out", str(tmp_path / "x"),
                 "--save", str(tmp_path / "y")]) == 2
    assert "needs --adapt" in capsys.readouterr().err


def test_mad_blocks_cover_every_layer_once():
    from ragstereo.inference.adaptation import mad_blocks
    from ragstereo.nn.network import NetConfig, layer_names

    layers = layer_names(NetConfig())
    blocks = mad_blocks(layers)
    assert len(blocks) == 5 and sorted(sum(blocks, [])) == sorted(layers)
    assert blocks[0] == ["feature_stem0", "feature_stem1", "feature_stem2"] and blocks[4] == ["matching_head"]
    with pytest.raises(ValueError):
        mad_blocks(layers + ["extra"])


@pytest.mark.slow
def test_export_of_a_routed_model_includes_the_router_graph(model, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    out = tmp_path / "onnx"
    assert main(["export", "--model", str(model), "--out", str(out), "--size", "48x96"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    routing = manifest["routing"]
    assert set(manifest["paths"]) == {"cloudy", "foggy"} and routing["file"] == "router.onnx"
    assert routing["scenes"] == ["cloudy", "foggy"] and routing["size"] == [48, 96] and len(routing["calibration"]) == 2
    printed = capsys.readouterr().out
    diff = float(printed.split("largest reconstruction-error difference ")[1].split(" of")[0])
    assert diff < 1e-4, printed
