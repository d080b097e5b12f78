"""The Middlebury 2014 Motorcycle pair that scikit-image ships, as a benchmark."""

import pytest

from ragstereo.cli import main
from ragstereo.data import formats
from ragstereo.data.benchmarks import load_benchmark
from ragstereo.data.dataset import load_record
from ragstereo.inference.geometry import read_calib

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def motorcycle():
    pytest.importorskip("skimage")
    return load_benchmark("middlebury-motorcycle", progress=False)


def test_the_pair_is_written_in_the_middlebury_layout_and_read_at_the_benchmark_size(motorcycle):
    (scene,) = motorcycle
    assert scene.name == "motorcycle" and not scene.train and len(scene.test) == 1
    record = scene.test[0]
    full, valid_full = formats.read_pfm_disparity(record.disparity)
    assert full.shape == (500, 741) and 0.85 < valid_full.mean() < 0.99 and full.max() < 61
    sample = load_record(record)
    assert sample["left"].shape == (3, 250, 370) and sample["disparity"].shape == (250, 370)
    assert float(sample["disparity"][sample["valid"]].max()) == pytest.approx(full.max() * 370 / 741, rel=0.02)
    camera = read_calib(record.meta["calib"])
    assert camera.focal == pytest.approx(994.978) and camera.baseline == pytest.approx(0.193001)
    assert camera.doffs == pytest.approx(31.086)


def test_sgbm_on_the_real_pair_is_far_better_than_chance(motorcycle, capsys):
    pytest.importorskip("cv2")
    assert main(["sgbm", "--benchmark", "middlebury-motorcycle", "--scene", "motorcycle"]) == 0
    out = capsys.readouterr().out
    epe = float(out.split("EPE ")[1].split(" px")[0])
    assert epe < 3.0, out
