"""make-synthetic and benchmark loading through the real CLI and DrivingStereo loader."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from ragstereo.cli import main
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.data.dataset import SceneDataset


@pytest.mark.slow
def test_make_synthetic_writes_scenes_the_loader_reads(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["make-synthetic", "--benchmark", "synthetic-weather", "--out", str(out), "--preset", "smoke",
                 "--pairs", "5", "--size", "36x72", "--seed", "3"]) == 0
    assert "wrote 4 scenes" in capsys.readouterr().out
    meta = json.loads((out / "benchmark.json").read_text())
    assert [s["name"] for s in meta["scenes"]] == ["cloudy", "foggy", "rainy", "sunny"]
    img = Image.open(out / "cloudy" / "left-image-half-size" / "000000.png")
    assert img.size == (72, 36) and img.mode == "RGB"
    stream = load_benchmark("synthetic-weather", data_root=out, preset="smoke", seed=3)
    assert [s.name for s in stream] == ["cloudy", "foggy", "rainy", "sunny"]
    assert all(len(s.train) + len(s.val) == 4 and len(s.test) == 1 for s in stream)
    assert SceneDataset(stream[2].test)[0]["left"].shape == (3, 36, 72)


def test_load_benchmark_renders_on_first_use_and_reuses():
    stream = load_benchmark("synthetic-weather", preset="smoke", progress=False)
    scene = stream[0]
    assert scene.name == "cloudy"
    assert len(scene.train) + len(scene.val) == 8 and len(scene.test) == 4 and len(scene.val) >= 1
    assert not {r.left for r in scene.val} & {r.left for r in scene.train}
    sample = SceneDataset(scene.test)[0]
    assert sample["left"].shape == (3, 48, 96) and sample["valid"].any()
    meta = Path(scene.meta["root"]) / "benchmark.json"
    mtime = meta.stat().st_mtime_ns
    load_benchmark("synthetic-weather", preset="smoke", progress=False)  # must not render again
    assert meta.stat().st_mtime_ns == mtime


def test_non_empty_out_is_refused_and_left_alone(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["make-synthetic", "--out", str(out), "--preset", "smoke"]) == 2
    assert "does not hold this benchmark" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy"]  # no partial folder left behind
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


@pytest.mark.parametrize("argv, message", [
    (["make-synthetic", "--out", "x", "--benchmark", "kitti-raw-roads"], "real dataset"),
    (["make-synthetic", "--out", "x", "--benchmark", "nope"], "unknown benchmark"),
    (["make-synthetic", "--out", "x", "--pairs", "1"], "at least 2"),
])
def test_bad_arguments_exit_non_zero(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_console_script_lists_benchmarks():
    res = subprocess.run([sys.executable, "-m", "ragstereo.cli", "benchmarks", "--json"], capture_output=True,
                         text=True, check=True)
    names = json.loads(res.stdout)
    assert names["synthetic-weather"]["scenes"] == ["cloudy", "foggy", "rainy", "sunny"]
    assert names["cross-dataset"]["synthetic"] is False


@pytest.mark.slow
def test_two_processes_rendering_the_same_benchmark_both_succeed(tmp_path):
    # two runs started together both render the benchmark into the cache: the second to finish
    # keeps the first one's copy instead of failing on the occupied folder
    env = {**__import__("os").environ, "RAGSTEREO_CACHE": str(tmp_path / "cache")}
    code = ("from ragstereo.data.benchmarks import load_benchmark; "
            "print(len(load_benchmark('synthetic-weather', preset='smoke', progress=False)))")
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-500:] for _, err in outs]
    assert [out.strip() for out, _ in outs] == ["4", "4"]
    synthetic = tmp_path / "cache" / "synthetic"
    from ragstereo.data.synthetic import GENERATOR_VERSION

    assert [p.name for p in synthetic.iterdir()] == [f"synthetic-weather-smoke-seed0-v{GENERATOR_VERSION}"]  # no partial
