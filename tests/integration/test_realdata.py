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


def test_evaluate_puts_sgbm_and_the_error_by_disparity_band_beside_the_network(motorcycle, capsys):
    pytest.importorskip("cv2")
    from ragstereo.inference.pretrained import shipped_base_model

    assert main(["evaluate", "--model", str(shipped_base_model()), "--benchmark", "middlebury-motorcycle-quarter",
                 "--sgbm", "--bands", "0,4,8,12,16", "--auto-scale"]) == 0
    out = capsys.readouterr().out
    line = lambda start: next(text.strip() for text in out.splitlines() if text.strip().startswith(start))
    value = lambda text: float(text.split("EPE")[1].split("px")[0])
    epe, sgbm = value(line("motorcycle")), value(line("SGBM"))
    assert 0 < sgbm < 3.0 and "range 15 px" in line("SGBM"), out
    chosen = float(out.split("scale chosen per pair (")[1].split(")")[0])
    assert 2 <= chosen <= 2.5, out  # 15 px fills little of the network's 36: enlarged towards 85 % of it, at most 2.5x
    shares = [float(v) for v in line("share of the pixels").split("pixels")[1].split("%") if v.strip()]
    assert sum(shares) == pytest.approx(100, abs=0.3)  # every valid pixel is below 16 px at quarter size
    cells = line("network EPE / bias").split("bias")[1].split()
    network = [float(c) for c in cells[::3]]  # "0.93 / +0.74" per band
    assert len(network) == 4 and sum(s / 100 * e for s, e in zip(shares, network)) == pytest.approx(epe, abs=0.02)


def test_the_polish_lowers_the_shipped_base_s_error_on_the_real_pair(motorcycle):
    import numpy as np

    import ragstereo

    sample = load_record(motorcycle[0].test[0])
    left, right = (sample[k].permute(1, 2, 0).numpy() for k in ("left", "right"))
    truth, valid = sample["disparity"].numpy(), sample["valid"].numpy().astype(bool)
    model = ragstereo.load_model("pretrained")
    raw = np.abs(model.predict(left, right, polish=False) - truth)[valid].mean()
    polished = np.abs(model.predict(left, right) - truth)[valid].mean()
    assert model.last.polished and polished < 0.9 * raw  # 1.297 -> 1.087 px when the defaults were chosen
