"""predict on onnxruntime: the same resizing, scale and answer as on PyTorch, and no PyTorch imported."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from ragstereo.cli import main
from ragstereo.data.formats import read_disparity, write_image
from ragstereo.inference.api import load_model
from ragstereo.inference.export import export_model, shifted_pair
from ragstereo.inference.model import OnePath, save_stereonet
from ragstereo.inference.onnx_predict import GRAPHS, OnnxStereo, exported_graph
from ragstereo.inference.shipped import shipped_base_model
from ragstereo.inference.sizing import resize

ort = pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")


@pytest.mark.parametrize("size, antialias", [((17, 29), True), ((61, 90), False), ((37, 53), False), ((20, 80), True)])
def test_resize_is_torchs_bilinear_interpolation(size, antialias):
    x = torch.rand(2, 3, 37, 53, generator=torch.Generator().manual_seed(0))
    want = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=antialias).numpy()
    got = resize(x.numpy(), size, antialias=antialias)
    assert got.shape == want.shape and got.dtype == np.float32
    assert np.abs(got - want).max() < 1e-5  # float32 rounding of the weights; a wrong kernel errs by 1e-2


def _pair(size=(100, 150), disparity=9):
    left, right = shifted_pair(size, disparity, torch.Generator().manual_seed(3))
    return [(x[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for x in (left, right)]


@pytest.mark.slow
def test_onnxruntime_answers_as_pytorch_does_until_the_weights_change(tmp_path, sensitive_net):
    folder = tmp_path / "model"
    save_stereonet(folder, sensitive_net)
    weights = json.loads((folder / "manifest.json").read_text())["weights"]
    export_model(OnePath(sensitive_net), folder / GRAPHS, size=(48, 96), weights=weights)
    graph, why = exported_graph(folder)
    assert graph is not None, why
    fast, model = OnnxStereo(graph), load_model(folder)
    left, right = _pair()
    for scale in (None, 0.5, 1.5):
        got, want = (m.predict(left, right, scale=scale, polish=False) for m in (fast, model))
        assert got.shape == want.shape == left.shape[:2]
        assert np.abs(got - want).max() < 1e-3, scale
        assert fast.last.size == model.last.size and fast.last.scale == pytest.approx(model.last.scale, rel=1e-5)
    assert fast.last.chosen is False and model.last.chosen is False
    got, want = fast.predict(left, right), model.predict(left, right)  # both engines polish the same answer
    assert fast.last.polished and model.last.polished and np.abs(got - want).mean() < 1e-3
    assert fast.last.chosen and fast.last.estimate == pytest.approx(model.last.estimate, rel=1e-5)
    assert fast.last.scale == pytest.approx(model.last.scale, rel=1e-5)  # the polished answer's limit on both

    with torch.no_grad():
        next(sensitive_net.parameters()).add_(0.01)
    save_stereonet(folder, sensitive_net)  # new weights, the old export beside them
    graph, why = exported_graph(folder)
    assert graph is None and "other weights" in why


def test_the_shipped_base_carries_an_export_of_its_weights():
    graph, why = exported_graph(shipped_base_model())  # fails when the base is trained anew and not exported again
    assert graph is not None, why


def test_predict_runs_the_shipped_base_on_onnxruntime_without_importing_torch(tmp_path):
    left, right = _pair((90, 130))
    write_image(tmp_path / "l.png", left)
    write_image(tmp_path / "r.png", right)
    code = ("import sys; from ragstereo.cli import main; "
            f"rc = main(['predict', '--left', '{tmp_path}/l.png', '--right', '{tmp_path}/r.png', '--out', "
            f"'{tmp_path}/fast.png']); print('torch imported:', 'torch' in sys.modules); sys.exit(rc)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "on cpu, onnxruntime" in done.stdout and "torch imported: False" in done.stdout
    assert main(["predict", "--left", str(tmp_path / "l.png"), "--right", str(tmp_path / "r.png"),
                 "--out", str(tmp_path / "slow.png"), "--engine", "torch"]) == 0
    fast, slow = (read_disparity(tmp_path / f"{name}.png", "kitti")[0] for name in ("fast", "slow"))
    assert np.abs(fast - slow).max() <= 1 / 256 + 1e-6  # one step of the 16-bit PNG's code at most


def test_engine_onnxruntime_says_why_it_cannot_run(tmp_path, capsys, sensitive_net):
    left, right = _pair((60, 90))
    write_image(tmp_path / "l.png", left)
    write_image(tmp_path / "r.png", right)
    args = ["predict", "--left", str(tmp_path / "l.png"), "--right", str(tmp_path / "r.png"), "--out",
            str(tmp_path / "d.png"), "--engine", "onnxruntime"]
    assert main(args + ["--refine", "1"]) == 2
    assert "--refine runs on PyTorch" in capsys.readouterr().err
    assert not (tmp_path / "d.png").exists()
    model = tmp_path / "model"
    save_stereonet(model, sensitive_net)
    assert main(args + ["--model", str(model)]) == 2
    assert "holds no ONNX export" in capsys.readouterr().err
